"""The command line starts without what its commands need: `sgmorph --help` imports neither
torch, PyBullet, DuckDB, gymnasium nor any command's module, and still lists every command
with its own help; a command imports only its own module; no usage error and no command's
`--help` imports torch, PyBullet, DuckDB, pyarrow, gymnasium or numpy."""

from __future__ import annotations

import inspect
import json
import subprocess
import sys

import pytest

from sgmorph_cli.app import COMMANDS, load_commands

HEAVY = ("torch", "pybullet", "duckdb", "gymnasium", "numpy")


def imported_by(*args: str, cwd: str | None = None) -> tuple[set[str], str]:
    """(modules a fresh `sgmorph ARGS` process (in `cwd`) has imported when it exits, its stdout)."""
    code = ("import json, sys\nsys.argv = ['sgmorph', *sys.argv[1:]]\nfrom sgmorph_cli.app import main\n"
            "try:\n    main()\nexcept SystemExit:\n    pass\n"
            "print('\\nMODULES ' + json.dumps(sorted(sys.modules)))\n")
    done = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=60,
                          env={"COLUMNS": "200", "PATH": ""}, cwd=cwd)
    text, _, modules = done.stdout.rpartition("\nMODULES ")
    return set(json.loads(modules)), text


def test_help_imports_no_heavy_library_and_no_command_module() -> None:
    modules, text = imported_by("--help")
    assert not {m for m in HEAVY if m in modules}
    assert not {m for m in modules if m.startswith("sgmorph_cli.") and m.endswith("_cmd")}
    for name in COMMANDS:
        assert f" {name} " in text


def test_a_command_imports_its_own_module_only() -> None:
    modules, _ = imported_by("propose", "--no-such-flag")  # a usage error, answered by its module alone
    assert {m for m in modules if m.endswith("_cmd")} == {"sgmorph_cli.advisor_cmd"}
    assert "torch" not in modules and "pybullet" not in modules


def test_envs_without_a_store_reads_neither_duckdb_nor_arrow_nor_numpy_nor_yaml(tmp_path) -> None:
    modules, text = imported_by("envs", cwd=str(tmp_path))
    assert "halfcheetah" in text and "crawler" in text
    assert not {m for m in ("torch", "pybullet", "duckdb", "pyarrow", "jsonschema", "numpy", "yaml") if m in modules}


@pytest.mark.parametrize("module", sorted({module for module, _ in COMMANDS.values()}))
def test_the_listed_help_is_each_commands_own(module: str) -> None:
    commands = load_commands(module, None)
    assert set(commands) == {name for name, (m, _) in COMMANDS.items() if m == module}
    for name, command in commands.items():
        own = " ".join(inspect.cleandoc(command.help or "").split("\n\n")[0].split())
        assert COMMANDS[name][1] == own, name


STORE_COMMANDS = ("info", "query", "validate", "compact", "merge", "delete", "empty-trash", "settings", "models",
                  "proposals")


@pytest.mark.parametrize("args", [(*command, flag) for command in [(name,) for name in COMMANDS]
                                  + [("store", name) for name in STORE_COMMANDS]
                                  for flag in ("--no-such-flag", "--help")], ids=" ".join)
def test_a_usage_error_or_a_commands_help_imports_no_heavy_library(args: tuple[str, ...]) -> None:
    modules, text = imported_by(*args)
    assert not {m for m in (*HEAVY, "pyarrow") if m in modules}
    assert args[-1] != "--help" or "Usage: sgmorph" in text
