"""What every batch of episodes records about where it came from (the `provenance` JSON of the
episodes table, docs/store.md "Provenance"), and its purpose.

Each batch's provenance holds at least:

- `policy`: {"kind": "random" | "sac" | "specialist" | "generalist" | "import", ...}, with the
  model id of a stored specialist or generalist (`model_id`) and the content hash of an
  imported file (`file_hash`);
- `purpose`: one of PURPOSES. Training reads only "training" episodes unless asked
  (Store.load_transitions(purpose=None)); an episode stored without the key is "training";
- `seed`, `sgmorph_version`, `command_line` (the process's argv) and `host` ({"name": the
  host's name, "device": the torch device the policy ran on, "cpu" for one that runs no torch}).

Keys the writer gives win; the store fills in those it leaves out. A store whose settings
say `"provenance": "private"` (sgmorph.store.settings) writes what `private` leaves of it.
"""

from __future__ import annotations

import hashlib
import os
import platform
import shlex
import sys
from typing import Any

import sgmorph
from sgmorph.errors import StoreError

PURPOSES = ("training", "evaluation")
"""Why a batch was collected. Evaluation episodes (a stored policy measured, say) are kept out
of training unless asked for."""
TRAINING, EVALUATION = PURPOSES
DEFAULT_PURPOSE = TRAINING
PURPOSE_SQL = f"coalesce(json_extract_string(provenance, '$.purpose'), '{DEFAULT_PURPOSE}')"
"""An episode's purpose in SQL over the store's `episodes` view."""
POLICY_KINDS = ("random", "sac", "specialist", "generalist", "import")


def check_purpose(purpose: str) -> str:
    """`purpose` if it is one of PURPOSES, else StoreError naming the choices."""
    if purpose not in PURPOSES:
        raise StoreError(f"purpose must be one of {', '.join(PURPOSES)}, got {purpose!r}")
    return purpose


def policy_record(kind: str, provenance: dict[str, Any]) -> dict[str, Any]:
    """The `policy` entry of a batch whose episodes name the policy `kind` and that records
    `provenance` (a model id under `model_id` or `model`, an import's `content_hash`)."""
    if "content_hash" in provenance:
        return {"kind": "import", "file_hash": provenance["content_hash"], "recorded_as": kind}
    record: dict[str, Any] = {"kind": kind}
    model = provenance.get("model_id", provenance.get("model"))
    if model is not None:
        record["model_id"] = model
    return record


def batch_provenance(provenance: dict[str, Any], policy: str, seed: int | None = None) -> dict[str, Any]:
    """`provenance` with every key a batch records (module docstring) filled in where absent;
    StoreError for a purpose not in PURPOSES."""
    out = dict(provenance)
    out["purpose"] = check_purpose(str(out.get("purpose", DEFAULT_PURPOSE)))
    if not isinstance(out.get("policy"), dict):
        out["policy"] = policy_record(policy, out)
    out.setdefault("seed", seed)
    out.setdefault("sgmorph_version", sgmorph.__version__)
    out.setdefault("command_line", shlex.join(sys.argv))
    host = out.get("host") if isinstance(out.get("host"), dict) else {}
    out["host"] = {"name": platform.node(), "device": "cpu", **host}
    return out


def private(provenance: dict[str, Any]) -> dict[str, Any]:
    """`provenance` as a store shared with other labs keeps it: the host's name as
    "sha256:<16 hex digits>" (batches of one machine still group together), and every path, in
    the command line or as a value, cut to its file name (folders hold user and project names)."""
    out = {k: _file_name(v) if isinstance(v, str) and k != "command_line" else v for k, v in provenance.items()}
    host = dict(out.get("host") or {})
    if host.get("name") and not str(host["name"]).startswith("sha256:"):
        host["name"] = "sha256:" + hashlib.sha256(str(host["name"]).encode()).hexdigest()[:16]
    out["host"] = host
    if isinstance(out.get("command_line"), str):
        try:
            words = shlex.split(out["command_line"])
        except ValueError:  # unbalanced quotes: keep no words that could be paths
            words = out["command_line"].split()
        out["command_line"] = shlex.join(_file_name(w) for w in words)
    return out


def _file_name(word: str) -> str:
    """A path's file name ("--out=/home/me/x.png" → "--out=x.png"); other words as they are."""
    flag, sep, value = word.partition("=") if word.startswith("-") else ("", "", word)
    if os.sep in value or value.startswith("~"):
        value = os.path.basename(value.rstrip(os.sep)) or value
    return f"{flag}{sep}{value}"
