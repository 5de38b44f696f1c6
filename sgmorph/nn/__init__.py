"""Networks of sgmorph. Importing this package keeps freed tensor memory in the process
(sgmorph.nn.memory): every command that builds a network runs without re-faulting its pages."""

from sgmorph.nn.memory import retain_freed_memory

retain_freed_memory()
