"""Robustness sweeps: evaluate one design over grids or random samples of spec parameters, locally or on Dask.

A sweep point is a mapping ``{NAME: value}``. ``NAME`` is a dotted path into the spec
(``plant.parameters.J``, ``verification.sensor_lag``), ``sample_time``, or a named factor the spec's
plant or method declares (:meth:`~servosynth.plant_specs.base.PlantSpec.sweep_factors`,
:meth:`~servosynth.methods.base.Method.sweep_factors`), with its unit and valid range, e.g.
``friction_scale``, ``load_inertia_scale``, ``payload`` (kg), ``mu_scale``, ``sensor_lag`` (s);
``servosynth sweep SPEC --list-factors`` prints those of a spec. A name the spec does not know, or a
value outside a factor's range, is an :class:`~servosynth.errors.InputError` before anything runs.

Per point, :func:`evaluate_point` (a plain function of the spec mapping, the gains JSON and the point,
so it ships to Dask workers) returns the columns of :data:`METRICS`, computed by the method's
:meth:`~servosynth.methods.base.Method.evaluate_point`:

- ``stable``: the simulated loop stays bounded and settles (single joint: also the linear sampled
  loop's spectral radius below 1; robots: no divergence, no oscillation in the final dwell);
- ``limit_cycle_amplitude``: half peak-to-peak of the sustained oscillation in the tail (0 if none),
  output units (robots: rad, largest joint);
- ``steady_state_error``: ``|r - y|`` averaged over the tail (robots: largest joint at the end, rad);
- ``overshoot``: step overshoot, fraction of the step (robots: largest joint, fraction of its move);
- ``peak_effort``: largest ``|u|`` (single joint: input units; Kang: N·m; Nikolić: fraction of M_max).
"""

from __future__ import annotations

import copy
import itertools
import math
import sys
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from servosynth.errors import InputError
from servosynth.methods.base import METRICS  # re-exported: the Parquet columns

# -- sweep definitions ----------------------------------------------------------------------------


def parse_vary(text: str) -> tuple[str, np.ndarray]:
    """``NAME=start:stop:count`` -> (NAME, linspace(start, stop, count))."""
    name, sep, rng = text.partition("=")
    parts = rng.split(":")
    if not sep or not name.strip() or len(parts) != 3:
        raise InputError("--vary", f"expected NAME=start:stop:count, got {text!r}")
    try:
        a, b, n = float(parts[0]), float(parts[1]), int(parts[2])
    except ValueError:
        raise InputError(
            "--vary", f"start and stop must be numbers and count an integer in {text!r}"
        ) from None
    if n < 1 or not (math.isfinite(a) and math.isfinite(b)):
        raise InputError("--vary", f"count must be >= 1 and the bounds finite in {text!r}")
    return name.strip(), np.linspace(a, b, n)


def grid_points(varies: list[tuple[str, np.ndarray]]) -> list[dict[str, float]]:
    """Full factorial of the varied parameters, the last one varying fastest."""
    names = [n for n, _ in varies]
    if len(set(names)) != len(names):
        raise InputError("--vary", "a parameter is varied twice")
    return [
        dict(zip(names, map(float, vals), strict=True)) for vals in itertools.product(*(v for _, v in varies))
    ]


def sample_points(ranges: list[tuple[str, float, float]], n: int, seed: int) -> list[dict[str, float]]:
    """``n`` uniform random points in the box of ``ranges`` (name, lo, hi), reproducible from ``seed``."""
    rng = np.random.default_rng(seed)
    u = rng.random((n, len(ranges)))
    return [
        {name: float(lo + (hi - lo) * u[i, j]) for j, (name, lo, hi) in enumerate(ranges)} for i in range(n)
    ]


# -- applying a point to a spec -------------------------------------------------------------------


def _set_path(data: dict, path: str, value: float) -> None:
    keys = path.split(".")
    node = data
    for k in keys[:-1]:
        if isinstance(node, list):
            node = node[int(k)]
            continue
        if k not in node or node[k] is None:
            node[k] = {}
        node = node[k]
    last = keys[-1]
    if isinstance(node, list):
        node[int(last)] = value
    elif isinstance(node, dict):
        node[last] = value
    else:
        raise InputError(f"--vary {path}", "does not name a field of the spec")


def factors_of(spec) -> dict:
    """The named sweep factors of a validated spec: its plant's and its method's."""
    from servosynth import methods

    return {**spec.plant.sweep_factors(), **methods.get(spec.method.kind).sweep_factors(spec)}


def apply_point(spec_data: dict, point: dict[str, float]) -> tuple[dict, dict]:
    """A copy of the spec mapping with the point applied, and the run options it implies.

    Run options are what is not a spec field (e.g. the payload a robot task carries); the method's
    :meth:`~servosynth.methods.base.Method.evaluate_point` reads them.
    """
    from servosynth.spec import parse_spec

    data = copy.deepcopy(spec_data)
    opts: dict[str, float] = {}
    factors = None
    for name, v in point.items():
        if "." in name or isinstance(data.get(name), int | float):  # a spec path (sample_time: top level)
            _set_path(data, name, v)
            continue
        if factors is None:
            factors = factors_of(parse_spec(data, "spec"))
        f = factors.get(name)
        if f is None:
            known = ", ".join(sorted(factors)) or "none"
            raise InputError(
                f"--vary {name}", f"not a dotted spec path nor a factor of this spec (factors: {known})"
            )
        try:
            f.check(v)
        except ValueError as exc:
            raise InputError(f"--vary {name}", str(exc)) from None
        f.apply(data, float(v), opts)
    return data, opts


# -- per-point evaluation -------------------------------------------------------------------------


def _nan_row() -> dict:
    return {"stable": False, **{k: float("nan") for k in METRICS[1:]}}


def evaluate_point(spec_data: dict, gains_json: dict, point: dict[str, float]) -> dict:
    """Metrics of one sweep point: the spec mapping with ``point`` applied, simulated with ``gains_json``.

    Returns the point's values, the :data:`METRICS` and ``error`` (empty, or why the point could not be
    evaluated: a spec the point makes invalid, a simulator failure).
    """
    from servosynth import methods
    from servosynth.spec import parse_spec

    row: dict[str, Any] = dict(point)
    try:
        data, opts = apply_point(spec_data, point)
        spec = parse_spec(data, "spec")
        method = methods.get(spec.method.kind)
        # the gains on the point's own structure: a point may vary sample_time
        row.update(method.evaluate_point(spec, method.gains_of(spec, gains_json["gains"]), opts))
        row["error"] = ""
    except InputError as exc:
        row.update(_nan_row(), error=f"invalid point: {exc}")
    except (ValueError, RuntimeError, np.linalg.LinAlgError, FloatingPointError) as exc:
        row.update(_nan_row(), error=f"{type(exc).__name__}: {exc}")
    return row


# -- running --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SweepResult:
    """One row per point (``frame``: pandas DataFrame), how it ran and how long it took."""

    frame: Any = field(repr=False)
    varied: tuple[str, ...]
    executor: str
    workers: int
    wall_time_s: float

    @property
    def points_per_s(self) -> float:
        return len(self.frame) / self.wall_time_s if self.wall_time_s > 0 else float("inf")

    def plot(self):
        """Stability region and limit-cycle amplitude map over the first two varied parameters."""
        return plot_sweep(self.frame, self.varied)


def _progress(total: int, enabled: bool | None):
    from tqdm import tqdm

    if enabled is None:
        enabled = sys.stderr.isatty()
    return tqdm(total=total, disable=not enabled, unit="pt", desc="sweep", file=sys.stderr)


def run_sweep(
    spec_data: dict,
    gains_json: dict,
    points: list[dict[str, float]],
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool | None = None,
) -> SweepResult:
    """Evaluate every point; local processes by default, a ``dask.distributed`` cluster with ``scheduler``.

    Parameters
    ----------
    spec_data : dict
        The spec as a mapping (``yaml.safe_load`` of the file).
    gains_json : dict
        The JSON ``synth`` writes (or ``{"gains": {...}}``).
    points : list of dict
        From :func:`grid_points` or :func:`sample_points`.
    workers : int, optional
        Local processes (default: CPU count); 1 runs in this process. Ignored with ``scheduler``.
    scheduler : str, optional
        Address of a running Dask scheduler, e.g. ``tcp://127.0.0.1:8786``.
    progress : bool, optional
        tqdm bar on stderr; default when stderr is a terminal.
    """
    import os

    import pandas as pd

    if not points:
        raise InputError("sweep", "no points to evaluate")

    # a bad name or a point the spec rejects fails here, before work ships anywhere
    for p in (points[0], points[-1]):
        parse_spec_point(spec_data, p)
    t0 = time.perf_counter()
    rows: list[dict | None] = [None] * len(points)
    bar = _progress(len(points), progress)
    if scheduler is not None:
        from distributed import Client, as_completed

        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise InputError("--scheduler", f"cannot connect to {scheduler}: {exc}") from None
        try:
            n_workers = len(client.scheduler_info().get("workers", {}))
            futs = client.map(
                evaluate_point, [spec_data] * len(points), [gains_json] * len(points), points, pure=False
            )
            index = {f.key: i for i, f in enumerate(futs)}
            for fut in as_completed(futs):
                rows[index[fut.key]] = fut.result()
                bar.update()
        finally:
            client.close()
        executor = f"dask {scheduler}"
    else:
        n_workers = workers or os.cpu_count() or 1
        n_workers = min(n_workers, len(points))
        if n_workers == 1:
            for i, p in enumerate(points):
                rows[i] = evaluate_point(spec_data, gains_json, p)
                bar.update()
        else:
            from concurrent.futures import as_completed

            from servosynth.verification.parallel import local_pool

            # started once and reused; workers are clean like Dask's and never re-run the caller's script
            ex = local_pool(n_workers)
            futs = {ex.submit(evaluate_point, spec_data, gains_json, p): i for i, p in enumerate(points)}
            for fut in as_completed(futs):
                rows[futs[fut]] = fut.result()
                bar.update()
        executor = "local processes" if n_workers > 1 else "in process"
    bar.close()
    frame = pd.DataFrame(rows)
    varied = tuple(points[0])
    cols = list(varied) + list(METRICS) + ["error"]
    frame = frame[cols]
    frame["stable"] = frame["stable"].astype(bool)
    return SweepResult(frame, varied, executor, n_workers, time.perf_counter() - t0)


def write_parquet(frame, path) -> None:
    """Parquet file written whole or not at all."""
    import io

    from servosynth.io import write_atomic

    buf = io.BytesIO()
    frame.to_parquet(buf, index=False)
    write_atomic(path, buf.getvalue())


# -- summary plot ---------------------------------------------------------------------------------


def plot_sweep(frame, varied=None):
    """Stability region (stable / unstable markers) and a limit-cycle amplitude map.

    Two varied parameters: scatter over the plane; one: metrics against it.
    """
    import matplotlib.pyplot as plt

    varied = list(varied or [c for c in frame.columns if c not in (*METRICS, "error")])
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    st = frame["stable"].to_numpy(bool)
    amp = frame["limit_cycle_amplitude"].to_numpy(float)
    if len(varied) >= 2:
        x, y = frame[varied[0]].to_numpy(float), frame[varied[1]].to_numpy(float)
        ax = axes[0]
        ax.scatter(x[st], y[st], marker="o", c="tab:green", label="stable")
        ax.scatter(x[~st], y[~st], marker="x", c="tab:red", label="unstable")
        ax.set_xlabel(varied[0])
        ax.set_ylabel(varied[1])
        ax.set_title("stability region")
        ax.legend(fontsize=8)
        ax = axes[1]
        sc = ax.scatter(x, y, c=np.where(np.isfinite(amp), amp, np.nan), cmap="viridis", s=60)
        fig.colorbar(sc, ax=ax, label="limit-cycle amplitude")
        ax.set_xlabel(varied[0])
        ax.set_ylabel(varied[1])
        ax.set_title("limit-cycle amplitude")
    else:
        x = frame[varied[0]].to_numpy(float)
        order = np.argsort(x)
        axes[0].step(x[order], st[order].astype(float), where="mid")
        axes[0].set_yticks([0, 1], ["unstable", "stable"])
        axes[0].set_xlabel(varied[0])
        axes[0].set_title("stability")
        axes[1].plot(x[order], amp[order], "o-")
        axes[1].set_xlabel(varied[0])
        axes[1].set_ylabel("limit-cycle amplitude")
        axes[1].set_title("limit-cycle amplitude")
    fig.tight_layout()
    return fig


# -- command line ---------------------------------------------------------------------------------


def _parse_range(text: str) -> tuple[str, float, float]:
    name, _, rng = text.partition("=")
    parts = rng.split(":")
    if len(parts) not in (2, 3):
        raise InputError("--vary", f"expected NAME=lo:hi (or lo:hi:count) with --samples, got {text!r}")
    try:
        return name.strip(), float(parts[0]), float(parts[1])
    except ValueError:
        raise InputError("--vary", f"bounds must be numbers in {text!r}") from None


def add_parser(sub) -> None:
    """Register ``servosynth sweep`` on the CLI's subparsers."""
    from pathlib import Path

    s = sub.add_parser("sweep", help="evaluate a design over a grid or random samples of spec parameters")
    s.add_argument("spec", type=Path)
    s.add_argument(
        "--vary",
        action="append",
        default=[],
        metavar="NAME=start:stop:count",
        help="repeatable; full factorial (with --samples: NAME=lo:hi)",
    )
    s.add_argument("--samples", type=int, help="random uniform points in the --vary box instead of a grid")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--gains", type=Path, help="JSON written by synth (otherwise synth runs first)")
    s.add_argument("--out", type=Path, help="Parquet file, one row per point")
    s.add_argument("--list-factors", action="store_true", help="print the spec's named factors and exit")
    s.add_argument("--scheduler", help="dask.distributed scheduler address, e.g. tcp://127.0.0.1:8786")
    s.add_argument("--workers", type=int, help="local processes (default: CPU count)")
    s.set_defaults(func=cmd_sweep)


def cmd_sweep(args) -> int:
    import yaml

    from servosynth import methods
    from servosynth.io import check_output_path, load_design, load_spec_file

    spec = load_spec_file(args.spec)
    if args.list_factors:
        for name, f in sorted(factors_of(spec).items()):
            print(f"{name:<22}{f.unit:<6} [{f.bounds[0]:g}, {f.bounds[1]:g}]  {f.description}")
        return 0
    if args.out is None:
        raise InputError("--out", "required (a Parquet file, one row per point)")
    check_output_path(args.out, [args.spec, args.gains])
    if not args.vary:
        raise InputError("--vary", "give at least one NAME=start:stop:count")
    if args.samples is not None:
        if args.samples < 1:
            raise InputError("--samples", "must be >= 1")
        points = sample_points([_parse_range(v) for v in args.vary], args.samples, args.seed)
    else:
        points = grid_points([parse_vary(v) for v in args.vary])
    if args.workers is not None and args.workers < 1:
        raise InputError("--workers", "must be >= 1")
    data = yaml.safe_load(args.spec.read_text())
    for p in (points[0], points[-1]):  # a bad name or value fails here, before synth runs
        parse_spec_point(data, p)
    if args.gains:
        design = load_design(args.gains, spec, args.spec)
    else:
        print("no --gains: running synth first", file=sys.stderr)
        design = methods.get(spec.method.kind).synth(spec)
    res = run_sweep(data, {"gains": design.gains}, points, workers=args.workers, scheduler=args.scheduler)
    write_parquet(res.frame, args.out)
    f = res.frame
    bad = int((f["error"] != "").sum())
    print(
        f"sweep: {len(f)} points ({int(f['stable'].sum())} stable"
        + (f", {bad} not evaluated" if bad else "")
        + f") on {res.executor} ({res.workers} workers) in {res.wall_time_s:.1f} s "
        f"({res.points_per_s:.2f} points/s) -> {args.out}"
    )
    return 0


def parse_spec_point(spec_data: dict, point: dict[str, float]):
    """The validated spec of one sweep point (InputError naming the point's problem)."""
    from servosynth.spec import parse_spec

    return parse_spec(apply_point(spec_data, point)[0], "spec with the sweep point")
