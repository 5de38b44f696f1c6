"""Freed tensor memory stays in the process once sgmorph.nn is imported: repeated passes that
allocate and free 48 MiB tensors fault in almost no new pages; with
SGMORPH_KEEP_FREED_MEMORY=0 (glibc's own thresholds, under which blocks above 32 MiB are
always fresh mappings) every such tensor faults in all of its pages."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

STEPS = 20
PAGES_PER_STEP = 3 * 48 * 1024 * 1024 // 4096  # three temporaries of 48 MiB, 4 KiB pages

CHILD = f"""
import json, resource, torch
import sgmorph.nn
x = torch.ones(3072, 4096)
def step():
    return (torch.relu(x * 2) + 1).sum()
for _ in range(5):
    step()
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range({STEPS}):
    step()
print(json.dumps({{"faults": resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before}}))
"""


def page_faults(keep: str) -> int:
    env = {**os.environ, "SGMORPH_KEEP_FREED_MEMORY": keep}
    out = subprocess.run([sys.executable, "-c", CHILD], env=env, check=True, capture_output=True, text=True)
    return json.loads(out.stdout.splitlines()[-1])["faults"]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc")
def test_freed_tensors_are_reused_without_page_faults() -> None:
    fresh = STEPS * PAGES_PER_STEP
    assert page_faults("0") > fresh // 2
    assert page_faults("1") < fresh // 20
