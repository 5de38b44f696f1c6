"""Advisors that learn from evaluated designs (docs/advisor.md "Learned advisors"): a Gaussian
process on a graph's labels (sgmorph.store.labels), alone (`gp`) or with the generalist's
score as its prior mean (`hybrid`), and the held-out scorer the labelled-design benchmark
ranks them with.

    model = fit_labels(labels.unit, labels.value)                  # gp
    model = fit_labels(labels.unit, labels.value, critic_scores)   # hybrid
    mean, sd = model.predict(unit)                                 # evaluation-return units
    chosen = model.propose(candidates, q=3, seed=0)                # qLogNEI batch

One GP per graph: the graphs of a family have design spaces of different dimension and
meaning (hc2 has 2 lengths, hc6 has 6), so a shared GP with the graph as a feature would
need a kernel across spaces that do not line up; per graph, its inputs are the design in
the normalised space [-1, 1]^d the advisor searches (mapped to the unit cube BoTorch
expects) and its outcome the evaluation return, standardised over the graph's labels.

`hybrid`'s prior mean is m(ξ) = b + a·ŝ(ξ), with ŝ the generalist's score (the q advisor's
objective) standardised over the labels, and a, b fitted with the kernel by marginal
likelihood, a under a Normal(1, 1) prior: near the labels the GP corrects the critic, far
from them the prediction is the critic's score rescaled to returns. The kernel sees the
design only.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch


SCORE_WEIGHT_PRIOR = (1.0, 1.0)
"""hybrid: Normal(mean, sd) prior of the weight a of the critic's standardised score in the prior
mean (1: the critic is believed to rank as the labels do until they say otherwise)."""
AUTO_LABELS = {"hybrid": 4, "gp": 12}
"""auto: the fewest labels per graph from which each learned advisor is used (below them all:
q). Chosen on the tuning stores b10 and b11 of the labelled-design benchmark (docs/advisor.md,
"The labelled-design benchmark"): with 2 labels per graph the GPs rank designs they were not
fitted on at Kendall τ-b +0.04 [−0.12, +0.21] (gp) and −0.01 [−0.17, +0.15] (hybrid), below
the generalist's score there, +0.22 [−0.02, +0.44]; from 4 labels at +0.26 [+0.09, +0.42] to
+0.49 [+0.29, +0.66], hybrid level with gp at 4 and ahead from 8, intervals overlapping. gp was
never measured ahead of hybrid (at most 11 held-out labels per graph), so it waits for 12. The
held-out stores b20 and b21 put hybrid at 4 labels at +0.17 [−0.05, +0.38], level with the
generalist's +0.22 [+0.00, +0.43] there, and ahead from 8 (+0.30 [+0.13, +0.46])."""
MIN_LABELS = 2
"""A GP needs at least this many labels of a graph."""
QMC_SAMPLES = 256
"""Quasi-Monte-Carlo samples of qLogNoisyExpectedImprovement."""

ScoreFn = Callable[[np.ndarray], np.ndarray]
"""The generalist's score of designs in the normalised space: unit [P, d] -> [P]."""


def _botorch():  # botorch is imported when a GP is fitted, not when the CLI starts
    import botorch
    import gpytorch

    return botorch, gpytorch


def _unit_cube(unit: np.ndarray) -> torch.Tensor:
    """Designs in [-1, 1]^d as BoTorch's inputs in [0, 1]^d (float64)."""
    return torch.as_tensor((np.asarray(unit, dtype=np.float64) + 1.0) / 2.0, dtype=torch.float64)


@dataclass
class LabelModel:
    """A GP fitted to one graph's labels; predictions in evaluation-return units."""

    model: object
    """The fitted botorch SingleTaskGP (standardised outcome)."""
    y_mean: float
    y_sd: float
    score_mean: float | None = None
    """hybrid: the standardisation of the critic's score (None for gp)."""
    score_sd: float | None = None
    train_inputs: torch.Tensor | None = None

    @property
    def hybrid(self) -> bool:
        return self.score_mean is not None

    def inputs(self, unit: np.ndarray, score: np.ndarray | None = None) -> torch.Tensor:
        """The model's inputs of designs [P, d] in [-1, 1] (with the critic's score for hybrid)."""
        x = _unit_cube(np.asarray(unit).reshape(len(unit), -1))
        if not self.hybrid:
            return x
        if score is None:
            raise ValueError("the hybrid advisor needs the generalist's score of every design")
        s = (np.asarray(score, dtype=np.float64) - self.score_mean) / self.score_sd
        return torch.cat([x, torch.as_tensor(s, dtype=torch.float64)[:, None]], dim=1)

    def predict(self, unit: np.ndarray, score: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Posterior mean and sd of the evaluation return of designs [P, d] (normalised)."""
        with torch.no_grad():
            post = self.model.posterior(self.inputs(unit, score))
            mean = post.mean.squeeze(-1).numpy()
            sd = post.variance.clamp_min(0).sqrt().squeeze(-1).numpy()
        return mean * self.y_sd + self.y_mean, sd * self.y_sd

    def propose(self, unit: np.ndarray, q: int, seed: int, score: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """A batch of q of the candidate designs [P, d] by qLogNoisyExpectedImprovement over the
        labels (sequential greedy over the discrete candidates, BoTorch's optimize_acqf_discrete):
        their indices into the candidates, in the order chosen, and the batch's acquisition values."""
        botorch, _ = _botorch()
        from botorch.acquisition.logei import qLogNoisyExpectedImprovement
        from botorch.optim import optimize_acqf_discrete
        from botorch.sampling import SobolQMCNormalSampler

        choices = self.inputs(unit, score)
        sampler = SobolQMCNormalSampler(sample_shape=torch.Size([QMC_SAMPLES]), seed=seed)
        acq = qLogNoisyExpectedImprovement(self.model, X_baseline=self.train_inputs, sampler=sampler,
                                           prune_baseline=False)
        with torch.random.fork_rng():  # seeded without moving the caller's torch generator
            torch.manual_seed(seed)
            chosen, values = optimize_acqf_discrete(acq, q=min(q, len(choices)), choices=choices)
        index = [int(torch.nonzero((choices == c).all(dim=1))[0, 0]) for c in chosen]
        return np.array(index, dtype=np.int64), values.detach().numpy()


def _score_prior_mean(column: int):  # -> gpytorch.means.Mean (gpytorch is imported lazily)
    """hybrid's prior mean b + a·ŝ, ŝ the input column `column`, a under SCORE_WEIGHT_PRIOR."""
    _, gpytorch = _botorch()

    class ScorePrior(gpytorch.means.Mean):
        def __init__(self) -> None:
            super().__init__()
            self.register_parameter("weight", torch.nn.Parameter(torch.ones(1, dtype=torch.float64)))
            self.register_parameter("bias", torch.nn.Parameter(torch.zeros(1, dtype=torch.float64)))
            self.register_prior("weight_prior", gpytorch.priors.NormalPrior(*SCORE_WEIGHT_PRIOR), "weight")

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return self.bias + self.weight * x[..., column]

    return ScorePrior()


def fit_labels(unit: np.ndarray, value: np.ndarray, score: np.ndarray | None = None, seed: int = 0) -> LabelModel:
    """Fit a SingleTaskGP to labels: designs [n, d] in [-1, 1], their evaluation returns [n];
    with `score` (the generalist's score of each, [n]) the hybrid advisor's GP, whose prior
    mean is the rescaled score (module docstring). The outcome is standardised over the labels;
    hyperparameters by marginal likelihood (BoTorch's fit_gpytorch_mll), seeded."""
    botorch, gpytorch = _botorch()
    from botorch.models import SingleTaskGP
    from botorch.models.utils.gpytorch_modules import get_covar_module_with_dim_scaled_prior

    unit = np.asarray(unit, dtype=np.float64)
    y = np.asarray(value, dtype=np.float64)
    if len(y) < MIN_LABELS or unit.shape[0] != len(y):
        raise ValueError(f"a GP needs at least {MIN_LABELS} labels, one per design (got {len(y)} for {unit.shape[0]} designs)")
    y_mean, y_sd = float(y.mean()), float(y.std()) or 1.0
    label = LabelModel(None, y_mean, y_sd)
    if score is not None:
        s = np.asarray(score, dtype=np.float64)
        label.score_mean, label.score_sd = float(s.mean()), float(s.std()) or 1.0
    x = label.inputs(unit, score)
    d = unit.shape[1]
    covar = get_covar_module_with_dim_scaled_prior(ard_num_dims=d, active_dims=list(range(d)))
    mean = _score_prior_mean(d) if score is not None else None
    train_y = torch.as_tensor((y - y_mean) / y_sd, dtype=torch.float64)[:, None]
    # seeded without moving the caller's torch generator; the score column is not in [0, 1]
    # (BoTorch warns), but the kernel ignores it
    with torch.random.fork_rng(), warnings.catch_warnings():
        torch.manual_seed(seed)
        warnings.simplefilter("ignore", botorch.exceptions.InputDataWarning)
        model = SingleTaskGP(x, train_y, covar_module=covar, mean_module=mean)
        mll = gpytorch.mlls.ExactMarginalLogLikelihood(model.likelihood, model)
        try:
            botorch.fit_gpytorch_mll(mll)
        except botorch.exceptions.ModelFittingError:
            pass  # the priors' initial values stand: a GP on a handful of labels still predicts
    model.eval()
    label.model, label.train_inputs = model, x
    return label


def auto_advisor(labels: int) -> str:
    """The advisor `auto` uses for a graph with `labels` labels (AUTO_LABELS)."""
    if labels >= AUTO_LABELS["gp"]:
        return "gp"
    return "hybrid" if labels >= max(AUTO_LABELS["hybrid"], MIN_LABELS) else "q"


def held_out_scores(advisor: str, unit: np.ndarray, value: np.ndarray, n_labels: int, seed: int,
                    score_fn: ScoreFn | None = None) -> np.ndarray:
    """Score each of a graph's labelled designs [n, d] (normalised; `value` their evaluation
    returns) with `advisor` fitted on `n_labels` OTHER labels, never its own: for design i, a
    random subset of the rest (seeded by seed and i) is fitted and i predicted (posterior mean).

    advisor: "q" (score_fn itself, no labels used), "gp", "hybrid" (needs score_fn: the
    generalist's score of normalised designs) or "auto" (auto_advisor(n_labels)). Returns [n] scores, comparable within the graph."""
    unit, value = np.asarray(unit, dtype=np.float64), np.asarray(value, dtype=np.float64)
    n = len(value)
    if advisor == "auto":
        advisor = auto_advisor(n_labels)
    if advisor == "q":
        if score_fn is None:
            raise ValueError("the q advisor scores with the generalist: give score_fn")
        return np.asarray(score_fn(unit), dtype=np.float64)
    if advisor not in ("gp", "hybrid"):
        raise ValueError(f"advisor must be q, gp, hybrid or auto, not {advisor!r}")
    if not MIN_LABELS <= n_labels <= n - 1:
        raise ValueError(f"n_labels must be {MIN_LABELS} to {n - 1} (the other labels of the graph), got {n_labels}")
    if advisor == "hybrid" and score_fn is None:
        raise ValueError("the hybrid advisor needs score_fn (the generalist's score)")
    critic = np.asarray(score_fn(unit), dtype=np.float64) if advisor == "hybrid" else None
    out = np.empty(n)
    for i in range(n):
        others = np.delete(np.arange(n), i)
        train = np.random.default_rng([seed, i]).choice(others, n_labels, replace=False)
        model = fit_labels(unit[train], value[train], None if critic is None else critic[train], seed)
        mean, _ = model.predict(unit[i:i + 1], None if critic is None else critic[i:i + 1])
        out[i] = mean[0]
    return out
