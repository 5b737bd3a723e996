"""``rbfbot sweep SPEC.yaml``: a grid or a Monte Carlo over robot and controller parameters,
on Dask, batched onto the batch runner.

A spec (``config/sweeps/*.yaml``, :class:`SweepSpec`) names a base scenario, the torque laws
to compare, the parameters to vary (a uniform range or a list of values each) and the bars
a run must meet. The runs are cut into chunks of one torque law; each chunk is one Dask
task that builds its robots (:func:`make_variant`) and advances them together with
:func:`firmware_py.sim.batch.run_batch`. A local cluster is started by default;
``--scheduler ADDRESS`` uses any Dask scheduler.

Every finished chunk is appended to ``rows.csv`` at once, so an interrupted sweep loses at
most the chunks in flight and ``--resume`` does only the runs not yet in the file. With
``--format parquet`` (pyarrow, the ``parquet`` extra) the rows are also written as
``rows.parquet`` at the end. ``summary.json`` gives the pass rate per law, the worst runs
and what the failures share: per parameter, how far the failing runs sit from the passing
ones, and the value beyond which each law fails.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import json
import logging
import math
import random
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from firmware_py.core.config import ConfigError, choice, load, resolve, rng
from firmware_py.core.scenario_base import StartSpec
from firmware_py.sim.scenario import SimScenario, load_sim_scenario

__all__ = ["PARAMS", "SweepSpec", "load_spec", "make_variant", "plan", "run_sweep"]

#: What a spec may vary, and what it means.
PARAMS = {
    "mass_scale": "true mass x this",
    "inertia_scale": "true yaw inertia x this",
    "friction_scale": "true wheel friction x this",
    "wheel_radius_error": "true wheel radius x (1 + this), the controller keeps the nominal",
    "encoder_counts": "encoder counts per revolution",
    "encoder_noise_turns_s": "velocity noise of the encoders, turns/s",
    "push_n": "a 50 ms push of this many N at push_at_s, 90 deg to the left",
    "push_at_s": "when the push comes, s",
    "start_offset_m": "start pose this far to the side of the path, m",
    "learning_rate": "RBF learning rate F",
    "width_scale": "RBF widths x this",
    "gain_scale": "RBF gain K x this",
    "sigma": "RBF leak sigma",
    "seed": "encoder noise seed",
    "delay_periods": "transport delay, control periods (torque acts this many periods late)",
}
_INT_PARAMS = ("encoder_counts", "seed", "delay_periods")


@dataclass(frozen=True, slots=True)
class ParamSpec:
    name: str = field(metadata=choice(*PARAMS))
    #: A uniform range [low, high] (Monte Carlo), or grid points between them ...
    low: float = field(default=0.0, metadata=rng(-1e6, 1e6))
    high: float = field(default=0.0, metadata=rng(-1e6, 1e6))
    #: ... or exactly these values.
    values: tuple[float, ...] = ()
    #: Grid points over [low, high] (grid mode; ignored when ``values`` are given).
    points: int = field(default=3, metadata=rng(1, 1000))

    def validate(self, source: str, prefix: str) -> None:
        lo, hi = _PARAM_RANGES.get(self.name, (-1e6, 1e6))
        for key, vals in (("values", self.values), ("low", (self.low,)),
                          ("high", (self.high,))):
            for v in vals:
                if not lo <= v <= hi:
                    raise ConfigError(source, f"{prefix}.{key}",
                                      f"{v!r} is out of range for {self.name}: [{lo}, {hi}]")


#: Parameters whose values have a narrower range than [-1e6, 1e6].
_PARAM_RANGES = {"delay_periods": (0.0, 100.0)}


@dataclass(frozen=True, slots=True)
class BarsSpec:
    """What a run must meet to pass."""

    max_rms_err_after_settle_m: float = field(default=0.02, metadata=rng(0.0, 1e3,
                                                                          lo_open=True))
    max_peak_torque_nm: float = field(default=1.9, metadata=rng(0.0, 1e3, lo_open=True))


@dataclass(frozen=True, slots=True)
class SweepSpec:
    name: str
    scenario: str = "lemniscate_short"
    torque_laws: tuple[str, ...] = ("rbf", "pd")
    mode: str = field(default="monte_carlo", metadata=choice("monte_carlo", "grid"))
    #: Runs per torque law (Monte Carlo).
    samples: int = field(default=100, metadata=rng(1, 1_000_000))
    seed: int = field(default=0, metadata=rng(0, 2**31 - 1))
    #: Runs per Dask task (one batch).
    chunk: int = field(default=50, metadata=rng(1, 100_000))
    params: tuple[ParamSpec, ...] = ()
    bars: BarsSpec = BarsSpec()

    def validate(self, source: str, prefix: str) -> None:
        from firmware_py.control.law_names import TORQUE

        for i, law in enumerate(self.torque_laws):
            if law not in TORQUE:
                raise ConfigError(source, (f"{prefix}." if prefix else "") + f"torque_laws[{i}]",
                                  f"{law!r} is not a torque law: one of {', '.join(TORQUE)}")


def load_spec(name_or_path: str) -> SweepSpec:
    """A sweep file: a name in ``sweeps/`` of the config folders, or a path."""
    return load(SweepSpec, resolve(name_or_path, "sweeps"))


def plan(spec: SweepSpec) -> list[dict[str, Any]]:
    """Every run of the sweep: ``{"run": id, "law": ..., <param>: value, ...}``, in a fixed
    order (one seed, one plan)."""
    g = random.Random(spec.seed)
    points: list[dict[str, float]] = []
    if spec.mode == "grid":
        points = [{}]
        for p in spec.params:
            vals = list(p.values) or ([p.low] if p.points == 1 else [
                p.low + (p.high - p.low) * i / (p.points - 1) for i in range(p.points)])
            points = [{**pt, p.name: v} for pt in points for v in vals]
    else:
        for _ in range(spec.samples):
            points.append({p.name: (g.choice(p.values) if p.values
                                    else g.uniform(p.low, p.high)) for p in spec.params})
    runs = []
    for law in spec.torque_laws:
        for pt in points:
            row = {k: (int(round(v)) if k in _INT_PARAMS else float(v)) for k, v in pt.items()}
            runs.append({"run": len(runs), "law": law, **row})
    return runs


def make_variant(base: SimScenario, run: dict[str, Any]) -> SimScenario:
    """One run's robot: the base scenario with the run's parameters applied."""
    from firmware_py.sim.batch import variant
    from sim_target.physics.events import EventSpec

    true = base.plant.true_robot
    true = dataclasses.replace(
        true, mass_kg=true.mass_kg * run.get("mass_scale", 1.0),
        yaw_inertia_kgm2=true.yaw_inertia_kgm2 * run.get("inertia_scale", 1.0),
        friction_nms_per_rad=true.friction_nms_per_rad * run.get("friction_scale", 1.0),
        wheel_radius_m=true.wheel_radius_m * (1.0 + run.get("wheel_radius_error", 0.0)))
    enc = base.plant.config.encoder
    enc = dataclasses.replace(
        enc, counts_per_rev=int(run.get("encoder_counts", enc.counts_per_rev)),
        vel_noise_turns_s=run.get("encoder_noise_turns_s", enc.vel_noise_turns_s),
        seed=int(run.get("seed", run["run"] + 1)))
    events = tuple(base.plant.config.events)
    if run.get("push_n", 0.0) > 0.0:
        events += (EventSpec(at_s=run.get("push_at_s", base.scenario.duration_s / 2),
                             kind="force", magnitude_n=run["push_n"], direction_deg=90.0,
                             duration_s=0.05),)
    rbf = base.controller.rbf
    rbf = dataclasses.replace(
        rbf, learning_rate=run.get("learning_rate", rbf.learning_rate),
        widths=tuple(w * run.get("width_scale", 1.0) for w in rbf.widths),
        gain_k=tuple(k * run.get("gain_scale", 1.0) for k in rbf.gain_k),
        sigma=run.get("sigma", rbf.sigma))
    ctrl = dataclasses.replace(base.controller, rbf=rbf, torque=run["law"])
    start = base.scenario.start
    if run.get("start_offset_m", 0.0):
        x, y, th = start.pose
        d = run["start_offset_m"]
        start = StartSpec(pose=(x - d * math.sin(math.radians(th)),
                                y + d * math.cos(math.radians(th)), th),
                          velocity=start.velocity)
    plant = dataclasses.replace(base.plant.config.plant, delay_steps=int(
        run.get("delay_periods", base.plant.config.plant.delay_steps)))
    return variant(base, true_robot=true, controller=ctrl, events=events, encoder=enc,
                   start=start, plant_options=plant)


def run_chunk(scenario: str, runs: list[dict[str, Any]], bars: dict[str, float]
              ) -> list[dict[str, Any]]:
    """One Dask task: the runs (one torque law) as one batch; a row per run."""
    from firmware_py.sim.batch import run_batch

    base = load_sim_scenario(scenario)
    result = run_batch([make_variant(base, r) for r in runs], engine="auto")
    rows = []
    for r, s in zip(runs, result.summaries):
        rms, peak = s["rms_pos_err_after_settle_m"], s["peak_torque_nm"]
        why = []
        if not (math.isfinite(rms) and rms <= bars["max_rms_err_after_settle_m"]):
            why.append("rms")
        if not (math.isfinite(peak) and peak <= bars["max_peak_torque_nm"]):
            why.append("torque")
        rows.append({**r, "rms_err_after_settle_m": rms, "max_err_m": s["max_pos_err_m"],
                     "peak_torque_nm": peak, "final_weight_norm": s["final_weight_norm"],
                     "pass": not why, "fail": "+".join(why)})
    return rows


def _read_done(path: Path) -> list[dict[str, Any]]:
    if not path.exists():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def summarise_rows(rows: list[dict[str, Any]], spec: SweepSpec) -> dict[str, Any]:
    """Pass rate per law, the worst runs, and what the failures share."""
    def num(r: dict[str, Any], k: str) -> float:
        try:
            return float(r[k])
        except (KeyError, TypeError, ValueError):
            return math.nan

    out: dict[str, Any] = {"runs": len(rows), "laws": {}}
    names = [p.name for p in spec.params]
    for law in spec.torque_laws:
        mine = [r for r in rows if r["law"] == law]
        ok = [r for r in mine if str(r["pass"]) in ("True", "true", "1")]
        bad = [r for r in mine if r not in ok]
        shares = {}
        for name in names:
            pts = sorted((num(r, name), r in bad) for r in mine)
            if not bad or not ok or pts[0][0] == pts[-1][0]:
                continue
            mb = sum(v for v, b in pts if b) / len(bad)
            mo = sum(v for v, b in pts if not b) / len(ok)
            span = pts[-1][0] - pts[0][0]
            # failure rate in five bins of equal count: where it crosses one half is the
            # boundary (None: it never does)
            k = len(pts)
            bins = [pts[i * k // 5:(i + 1) * k // 5] for i in range(5)]
            rates = [{"from": b[0][0], "to": b[-1][0],
                      "fail_rate": sum(1 for _, f in b if f) / len(b)} for b in bins if b]
            side = "high" if mb > mo else "low"
            order = rates if side == "high" else rates[::-1]
            edge = next((r["from"] if side == "high" else r["to"] for r in order
                         if r["fail_rate"] > 0.5), None)
            shares[name] = {"separation": abs(mb - mo) / span, "failing_side": side,
                            "fails_beyond": edge, "fail_rate_by_bin": rates}
        worst = sorted(mine, key=lambda r: -num(r, "rms_err_after_settle_m")
                       if math.isfinite(num(r, "rms_err_after_settle_m")) else -math.inf)[:5]
        out["laws"][law] = {
            "runs": len(mine), "pass_rate": len(ok) / len(mine) if mine else None,
            "worst": [{k: r[k] for k in ("run", *names, "rms_err_after_settle_m",
                                         "peak_torque_nm", "fail")} for r in worst],
            "failures_share": dict(sorted(shares.items(),
                                          key=lambda kv: -kv[1]["separation"])),
        }
    return out


def check_engine(spec: SweepSpec) -> None:
    """Refuse, before any work, a torque law the batch kernel has no lanes form of (each
    chunk is one batch on the default engine, :func:`~firmware_py.sim.batch.run_batch`):
    :class:`~firmware_py.sim.batch_jit.KernelUnsupported` naming the law. Without numba
    every law runs robot by robot."""
    from firmware_py.sim import batch_jit

    if not batch_jit.AVAILABLE:
        return
    base = load_sim_scenario(spec.scenario)
    for law in spec.torque_laws:
        why = batch_jit.lanes_refusal(base.controller.kinematic, law)
        if why is not None:
            raise batch_jit.KernelUnsupported(f"sweep {spec.name!r}: {why.split(';')[0]}")


def _warm_kernel(n_robots: int) -> None:
    """Compile the batch kernel of a chunk in this process when it is not cached yet,
    saying so on stderr (each local worker would otherwise compile it for itself)."""
    from firmware_py.sim import batch_jit

    note = batch_jit.compile_notice(n_robots) if batch_jit.AVAILABLE else None
    if note is not None:
        print(f"rbfbot sweep: {note}", file=sys.stderr, flush=True)
        batch_jit.warm(n_robots)


def run_sweep(spec: SweepSpec, out_dir: Path, *, scheduler: str | None = None,
              workers: int = 2, fmt: str = "csv", resume: bool = False,
              max_chunks: int | None = None, progress: bool = True) -> dict[str, Any]:
    """Run (the rest of) the sweep; returns the summary (also in ``summary.json``)."""
    from dask.distributed import Client, LocalCluster, as_completed

    out_dir.mkdir(parents=True, exist_ok=True)
    journal = out_dir / "rows.csv"
    if journal.exists() and not resume:
        journal.unlink()
    done = {int(r["run"]) for r in _read_done(journal)}
    todo = [r for r in plan(spec) if r["run"] not in done]
    chunks = []
    for law in spec.torque_laws:
        mine = [r for r in todo if r["law"] == law]
        chunks += [mine[i:i + spec.chunk] for i in range(0, len(mine), spec.chunk)]
    if max_chunks is not None:
        chunks = chunks[:max_chunks]
    bars = dataclasses.asdict(spec.bars)
    fields = ["run", "law", *[p.name for p in spec.params], "rms_err_after_settle_m",
              "max_err_m", "peak_torque_nm", "final_weight_norm", "pass", "fail"]
    # Dask's own INFO lines (workers, nannies, the scheduler closing) are not the user's
    # business unless they asked for debug logs.
    if not logging.getLogger().isEnabledFor(logging.DEBUG):
        logging.getLogger("distributed").setLevel(logging.WARNING)
    if scheduler is None:  # compile once here, so that the local workers load it
        _warm_kernel(spec.chunk)
    cluster = None if scheduler else LocalCluster(n_workers=workers, threads_per_worker=1,
                                                  processes=True, dashboard_address=None,
                                                  silence_logs=logging.WARNING)
    client = Client(scheduler or cluster)
    try:
        futures = [client.submit(run_chunk, spec.scenario, c, bars, pure=False)
                   for c in chunks]
        from rich.progress import Progress

        with Progress(disable=not progress, transient=True) as bar:
            task = bar.add_task(f"sweep {spec.name}", total=sum(len(c) for c in chunks))
            new = not journal.exists()
            with open(journal, "a", newline="") as f:
                w = csv.DictWriter(f, fieldnames=fields)
                if new:
                    w.writeheader()
                for fut in as_completed(futures):
                    rows = fut.result()
                    w.writerows(rows)
                    f.flush()
                    bar.advance(task, len(rows))
    except BaseException:
        # an interrupt: the workers are busy in the kernel, so the nannies kill them, as
        # they should; their warnings about it are not news to the user who pressed Ctrl-C
        if not logging.getLogger().isEnabledFor(logging.DEBUG):
            logging.getLogger("distributed").setLevel(logging.ERROR)
        raise
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    rows = _read_done(journal)
    if fmt == "parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq

        pq.write_table(pa.Table.from_pylist(rows), out_dir / "rows.parquet")
    summary = summarise_rows(rows, spec)
    summary["complete"] = len(rows) == len(plan(spec))
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    with contextlib.suppress(ImportError):  # matplotlib is the optional extra `plot`
        summary["figure"] = str(sweep_figure(rows, summary, out_dir))
    return summary


def sweep_figure(rows: list[dict[str, Any]], summary: dict[str, Any], out_dir: Path) -> Path:
    """Pass (o) and fail (x) of every run over the two parameters its failures share most,
    one panel per law."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    laws = list(summary["laws"])
    fig, axs = plt.subplots(1, len(laws), figsize=(5.5 * len(laws), 4.5), squeeze=False)
    for ax, law in zip(axs[0], laws):
        share = list(summary["laws"][law]["failures_share"]) or list(PARAMS)[:2]
        px, py = (share + share)[:2] if len(share) < 2 else share[:2]
        mine = [r for r in rows if r["law"] == law]
        for passed, mark, colour in ((True, "o", "tab:green"), (False, "x", "tab:red")):
            sel = [r for r in mine if (str(r["pass"]) in ("True", "true")) == passed]
            ax.scatter([float(r.get(px, 0.0) or 0.0) for r in sel],
                       [float(r.get(py, 0.0) or 0.0) for r in sel], marker=mark, s=14,
                       c=colour, label="pass" if passed else "fail")
        rate = summary["laws"][law]["pass_rate"]
        ax.set(xlabel=px, ylabel=py, title=f"{law}: pass rate "
               f"{'-' if rate is None else f'{100 * rate:.0f} %'}")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    path = out_dir / "sweep.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
