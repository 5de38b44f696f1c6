"""Shared timing of learning updates: variants against a plain reference, interleaved update by update in one
process; the plain references' optimiser, target update and policy sample; and three bounds on
the float32 update rate (FLOP over the host's product rate, the update's products replayed alone
in order, and each kind of its products timed alone on warm operands)."""

from __future__ import annotations

import json
import math
import os
import statistics
import time
from typing import Callable, Iterable

import torch
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils.flop_counter import FlopCounterMode

from sgmorph.nn.onednn import LINEAR_OP as ONEDNN_LINEAR, onednn_linear  # the kernel sgmorph's float32 layers call on some CPUs
from sgmorph.nn.precision import resolve_precision


LOG_SQRT_2PI = 0.5 * math.log(2 * math.pi)


def plain_adam(params: Iterable[torch.nn.Parameter], lr: float) -> torch.optim.Adam:
    """The references' optimiser, one per network: torch's Adam with its fused CPU kernel."""
    return torch.optim.Adam(params, lr=lr, fused=True)


def plain_polyak(targets: list[torch.Tensor], sources: list[torch.Tensor], tau: float) -> None:
    """The references' target update θ̂ <- θ̂ + τ (θ - θ̂), one foreach call over all parameters."""
    with torch.no_grad():
        torch._foreach_lerp_(targets, sources, tau)


def plain_steps(critic: torch.nn.Module, q_loss: torch.Tensor, q_opt: torch.optim.Optimizer,
                actor_loss: Callable[[], torch.Tensor], a_opt: torch.optim.Optimizer, targets: list[torch.Tensor],
                sources: list[torch.Tensor], tau: float) -> None:
    """The references' steps once the critic loss is built: a critic step, an actor step on
    actor_loss() with the critics frozen (no weight gradients are computed for them), Polyak."""
    q_opt.zero_grad()
    q_loss.backward()
    q_opt.step()
    critic.requires_grad_(False)
    pi_loss = actor_loss()
    a_opt.zero_grad()
    pi_loss.backward()
    a_opt.step()
    critic.requires_grad_(True)
    plain_polyak(targets, sources, tau)


def plain_tanh_gaussian(mean: torch.Tensor, log_std: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The references' policy sample, element-wise: a = tanh(u), u = mean + std ε, and
    log π(a) = log N(u; mean, std) - log(1 - a² + 1e-6) (CleanRL's correction)."""
    eps = torch.randn_like(mean)
    a = torch.tanh(mean + log_std.exp() * eps)
    return a, -0.5 * eps.square() - log_std - LOG_SQRT_2PI - torch.log(1 - a.square() + 1e-6)


def peak_matmul_gflops(size: int = 2048, repeats: int = 10) -> float:
    """This host's float32 matrix-product rate (GFLOP/s) at the current thread count: the fastest
    of `repeats` size x size x size products, by torch's own product (MKL) and, where torch has
    it, by oneDNN's linear kernel. Large products run closest to the CPU's peak, so GFLOP per
    update divided by this bounds the update rate of any float32 implementation."""
    generator = torch.Generator().manual_seed(0)
    a, b = torch.randn(size, size, generator=generator), torch.randn(size, size, generator=generator)
    products = [lambda: a @ b]
    if ONEDNN_LINEAR is not None:
        products.append(lambda: onednn_linear(a, b.t(), None))
    best = float("inf")
    for product in products:
        product()  # warm-up: thread pool, allocator, oneDNN's kernel
        for _ in range(repeats):
            start = time.perf_counter()
            product()
            best = min(best, time.perf_counter() - start)
    return 2 * size**3 / best / 1e9


def _linear_flop(x_shape: torch.Size, w_shape: torch.Size, *args: object, **kwargs: object) -> int:
    """FLOP of oneDNN's x Wᵀ (+ b): x [..., in], W [out, in]."""
    return 2 * math.prod(x_shape[:-1]) * w_shape[0] * w_shape[1]


def gflop_per_call(fn: Callable[[], object]) -> float:
    """Matrix-product GFLOP of one call of fn, forward and backward (torch's FlopCounterMode, with
    oneDNN's linear kernel counted too; element-wise work is not counted, so the bound it gives
    is generous)."""
    mapping = {} if ONEDNN_LINEAR is None else {ONEDNN_LINEAR: _linear_flop}
    with FlopCounterMode(display=False, custom_mapping=mapping) as counter:
        fn()
    return counter.get_total_flops() / 1e9


_PRODUCTS = {torch.ops.aten.mm, torch.ops.aten.addmm, torch.ops.aten.bmm, torch.ops.aten.baddbmm,
             *([] if ONEDNN_LINEAR is None else [ONEDNN_LINEAR])}


class OpRecorder(TorchDispatchMode):
    """Notes every aten op in `ops` (all ops if None) run under it, forward and backward, with
    its arguments and result. The default is the matrix products FlopCounterMode counts."""

    def __init__(self, ops: set | None = _PRODUCTS) -> None:
        super().__init__()
        self.ops = ops
        self.calls: list[tuple] = []

    def __torch_dispatch__(self, func, types, args=(), kwargs=None) -> object:
        kwargs = kwargs or {}
        out = func(*args, **kwargs)
        if self.ops is None or func.overloadpacket in self.ops:
            self.calls.append((func.overloadpacket, args, kwargs, out))
        return out


def _like(x: object) -> object:
    """Random data with x's shape, strides (transposed operands stay transposed) and dtype; non-tensors as they are."""
    if not isinstance(x, torch.Tensor):
        return x
    storage = 1 + sum((n - 1) * s for n, s in zip(x.shape, x.stride()))
    return torch.randn(storage, dtype=x.dtype).as_strided(x.shape, x.stride())


def _recorded_products(fn: Callable[[], object]) -> list[tuple]:
    """fn's matrix products, in order, as (op, its out= overload, operands, keyword arguments
    with a preallocated out): random operands of the recorded shapes and layouts. oneDNN's
    linear kernel has no out= overload: it is called as it was, and allocates its output."""
    with OpRecorder() as recorder:
        fn()
    calls = []
    for op, args, kwargs, out in recorder.calls:
        operands, options = [_like(a) for a in args], {k: _like(v) for k, v in kwargs.items()}
        has_out = op is not ONEDNN_LINEAR
        calls.append((op, op.out if has_out else op.default, operands, {**options, "out": _like(out)} if has_out else options))
    return calls


def product_replay(fn: Callable[[], object]) -> Callable[[], None]:
    """Run fn once and return a function that runs exactly its matrix products again (same
    shapes, layouts and order, into preallocated outputs) and nothing else: one replay takes
    the time fn's products take one after the other, with no other work between them."""
    calls = [(out_op, args, kwargs) for _, out_op, args, kwargs in _recorded_products(fn)]

    def replay() -> None:
        for op, args, kwargs in calls:
            op(*args, **kwargs)

    return replay


def product_times(fn: Callable[[], object], repeats: int = 7, calls: int = 5) -> list[dict[str, object]]:
    """fn's matrix products by kind (operation, operand shapes and strides), each kind timed
    alone on warm operands (median of `repeats` timings of `calls` calls in a row): how many
    of it one call of fn makes, the milliseconds they take and their GFLOP/s, slowest first.
    Their sum is the least time fn's products can take here, each at its own best rate."""
    kinds: dict[tuple, list] = {}
    for op, out_op, args, kwargs in _recorded_products(fn):
        layout = tuple((tuple(a.shape), a.stride()) for a in args if isinstance(a, torch.Tensor))
        kinds.setdefault((op.__name__, layout), [op, out_op, args, kwargs, 0])[4] += 1
    rows = []
    for (name, layout), (op, out_op, args, kwargs, count) in kinds.items():
        for _ in range(2):  # warm-up
            out_op(*args, **kwargs)
        timings = []
        for _ in range(repeats):
            start = time.perf_counter()
            for _ in range(calls):
                out_op(*args, **kwargs)
            timings.append((time.perf_counter() - start) / calls)
        seconds = statistics.median(timings)
        gflop = gflop_per_call(lambda: op(*args, **{k: v for k, v in kwargs.items() if k != "out"}))
        rows.append({"op": name, "operands": [list(shape) for shape, _ in layout],
                     "strides": [list(stride) for _, stride in layout],
                     "calls": count, "ms": round(count * seconds * 1e3, 3), "gflops": round(gflop / seconds)})
    return sorted(rows, key=lambda row: -row["ms"])


def products_only_rate(fn: Callable[[], object], runs: int = 5, seconds: float = 0.5) -> float:
    """Calls/s of fn's products alone (product_replay): median of `runs` timings of about `seconds` each."""
    replay = product_replay(fn)
    calls = max(3, round(seconds * rate(replay, 3)[0]))  # the 3 also warm up
    return statistics.median(rate(replay, calls)[0] for _ in range(runs))


def float32_ceiling(variants: dict[str, Callable[[], object]], names: list[str]) -> dict[str, object]:
    """Three bounds on the float32 update rate here, for the named variants: GFLOP per update over
    the host's best product rate (any implementation with these products' FLOP), the rate of
    the update's own products replayed alone (this implementation with zero other work), and
    the milliseconds of its products with each kind at its own best rate (product_times)."""
    peak = peak_matmul_gflops()
    gflop = {name: gflop_per_call(variants[name]) for name in names}
    replayed = {name: products_only_rate(variants[name]) for name in names}
    alone = {name: sum(row["ms"] for row in product_times(variants[name])) for name in names}
    return {"peak_gflops": round(peak, 1), "gflop_per_update": {k: round(v, 3) for k, v in gflop.items()},
            "max_updates_per_s": {k: round(peak / v, 1) for k, v in gflop.items()},
            "products_only_updates_per_s": {k: round(v, 1) for k, v in replayed.items()},
            "products_only_gflops": {k: round(v * gflop[k], 1) for k, v in replayed.items()},
            "products_alone_ms_per_update": {k: round(v, 1) for k, v in alone.items()}}


def rate(update: Callable[[], object], n: int) -> tuple[float, float]:
    """(updates per wall-clock second, updates per CPU second of this process)."""
    start, cpu = time.perf_counter(), time.process_time()
    for _ in range(n):
        update()
    return n / (time.perf_counter() - start), n / (time.process_time() - cpu)


def interleaved_rates(variants: dict[str, Callable[[], object]], updates: int) -> dict[str, tuple[float, float]]:
    """(updates per wall-clock second, per CPU second) of every variant over `updates` rounds in
    which each makes one update, in turn (the order reversed every other round). On a shared
    host whose speed changes from second to second, a slow spell then falls on every variant
    alike instead of on whichever ran `updates` updates in a row through it."""
    wall = dict.fromkeys(variants, 0.0)
    cpu = dict.fromkeys(variants, 0.0)
    names = list(variants)
    for r in range(updates):
        for name in names if r % 2 == 0 else names[::-1]:
            start, cpu_start = time.perf_counter(), time.process_time()
            variants[name]()
            wall[name] += time.perf_counter() - start
            cpu[name] += time.process_time() - cpu_start
    return {name: (updates / wall[name], updates / cpu[name]) for name in names}


def compare(variants: dict[str, Callable[[], object]], runs: int, updates: int, threads: int, warmup: int,
            float32: list[str]) -> None:
    """Time every variant `runs` times, each run `updates` interleaved rounds (interleaved_rates,
    after a warm-up), and print medians over the runs, ratios of the medians to the variant
    named "plain", the median of each run's own ratio, and the float32 ceiling of "plain" and
    the `float32` variants as JSON."""
    for fn in variants.values():
        rate(fn, warmup)
    wall: dict[str, list[float]] = {name: [] for name in variants}
    cpu: dict[str, list[float]] = {name: [] for name in variants}
    for _ in range(runs):
        for name, (w, c) in interleaved_rates(variants, updates).items():
            wall[name].append(w)
            cpu[name].append(c)
    report: dict[str, object] = {
        "threads": threads,
        "load_average": round(os.getloadavg()[0], 2),
        "auto_precision": resolve_precision("auto"),  # what the default picks on this CPU
    }
    for label, res in (("wall", wall), ("per_cpu_second", cpu)):
        med = {k: statistics.median(v) for k, v in res.items()}
        report[label] = {
            "runs": {k: [round(x, 2) for x in v] for k, v in res.items()},
            "median": {k: round(v, 2) for k, v in med.items()},
            "ratio_to_plain": {k: round(v / med["plain"], 2) for k, v in med.items() if k != "plain"},
            "median_run_ratio": {k: round(statistics.median(a / b for a, b in zip(v, res["plain"])), 2)
                                 for k, v in res.items() if k != "plain"},
        }
    report["float32_ceiling"] = float32_ceiling(variants, ["plain", *float32])
    print(json.dumps(report))
