"""docs/method.md names the function of each equation: every name it gives must exist, the
code of a row whose paper cell names an equation says so in its docstring, the losses and
targets compute the formulas of their rows, and Algorithm 1's function quotes its lines."""

from __future__ import annotations

import importlib
import inspect
import re
from pathlib import Path

import pytest
import torch

from sgmorph.rl.graph_sac import graph_q_target
from sgmorph.rl.sac import sac_policy_loss, sac_q_loss, sac_q_target
from sgmorph.rl.updates import soft_update

DOC = Path(__file__).resolve().parent.parent / "docs" / "method.md"
TEXT = DOC.read_text(encoding="utf-8")
NAME = r"`(sgmorph\.[A-Za-z_][\w.]*)`"


def resolve(name: str) -> object:
    """The object a dotted name denotes: the longest importable module prefix, then attributes."""
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        try:
            obj: object = importlib.import_module(".".join(parts[:k]))
        except ModuleNotFoundError:
            continue
        for attr in parts[k:]:
            obj = getattr(obj, attr)
        return obj
    raise ModuleNotFoundError(name)


def rows() -> list[tuple[str, list[str]]]:
    """(paper cell, code names) of every table row of the doc that names code."""
    found = []
    for line in TEXT.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        names = re.findall(NAME, cells[-1]) if line.startswith("|") else []
        if names:
            found.append((cells[0], names))
    return found


def test_every_function_named_in_method_md_exists() -> None:
    names = sorted(set(re.findall(NAME, TEXT)))
    assert len(names) > 30  # the doc really lists the code
    missing = []
    for name in names:
        try:
            obj = resolve(name)
        except (AttributeError, ModuleNotFoundError):
            missing.append(name)
            continue
        assert callable(obj), f"{name} is not a function or class"
    assert not missing, f"docs/method.md names what does not exist: {missing}"


@pytest.mark.parametrize("paper, names", [(p, n) for p, n in rows() if p.startswith("Eq. ")],
                         ids=lambda v: v if isinstance(v, str) else "")
def test_the_code_of_an_equation_names_it(paper: str, names: list[str]) -> None:
    equation = paper.split()[1].rstrip(",")  # "Eq. SAC::value, target" -> "SAC::value"
    for name in names:
        doc = inspect.getdoc(resolve(name)) or ""
        module_doc = inspect.getdoc(inspect.getmodule(resolve(name))) or ""
        assert equation in doc or equation in module_doc, f"{name} does not name Eq. {equation}"


def test_the_sac_rows_compute_their_formulas() -> None:
    torch.manual_seed(0)
    r, d, q_next, logp, gamma, alpha = torch.rand(6), torch.tensor([0., 1, 0, 0, 1, 0]), torch.randn(6), torch.randn(6), 0.9, 0.2
    y = sac_q_target(r, d, q_next, logp, gamma, alpha)
    torch.testing.assert_close(y, r + gamma * (1 - d) * (q_next - alpha * logp))
    q = torch.randn(2, 6)
    torch.testing.assert_close(sac_q_loss(q, y), sum(0.5 * ((q[k] - y) ** 2).mean() for k in range(2)))
    torch.testing.assert_close(sac_policy_loss(q[0], logp, alpha), (-q[0] + alpha * logp).mean())
    target, source = torch.nn.Linear(3, 2), torch.nn.Linear(3, 2)
    before = target.weight.detach().clone()
    soft_update(target, source, 0.25)
    torch.testing.assert_close(target.weight, 0.75 * before + 0.25 * source.weight)


def test_the_graph_sac_target_averages_q_over_nodes_and_takes_each_nodes_log_prob() -> None:
    class Structure:
        graph_of_node = torch.tensor([0, 0, 1, 1, 1])  # two transitions of 2 and 3 nodes

    class Batch:
        structure = Structure()

    r, d, q_next, logp = torch.tensor([1.0, 2.0]), torch.tensor([0.0, 1.0]), torch.tensor([3.0, 4.0]), torch.arange(5.0)
    y = graph_q_target(Batch(), r, d, q_next, logp, 0.5, 0.1)  # type: ignore[arg-type]
    torch.testing.assert_close(y, torch.tensor([1 + 0.5 * (3 - 0.0), 1 + 0.5 * (3 - 0.1), 2.0, 2.0, 2.0]))


def test_algorithm_1s_function_quotes_its_lines() -> None:
    section = TEXT[TEXT.index("## Algorithm 1"):]
    runner = re.findall(NAME, section.split("\n\n")[1])[-1]  # "... runs it through `X`, whose comments quote the lines"
    quotes = re.findall(r'#.*?"([^"]+)"', inspect.getsource(resolve(runner)))  # type: ignore[arg-type]
    assert len(quotes) >= 4, f"{runner} quotes {quotes}"
