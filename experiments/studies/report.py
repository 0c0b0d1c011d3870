"""``REPORT.md`` of ``wmrlab reproduce``: the paper's claims checked by number, and the questions
it leaves open, measured.

Every verdict is computed here from the runs' numbers (:func:`evaluate_claims`); a check passes
when its threshold holds in every seed. The value column gives the median and the range
(min-max) over the seeds.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from wmrlab.experiments.studies.reproduce import (
    ADAPTATION_FOLDER,
    FIELD,
    FIELD_CONTROLLERS,
    FIELD_FOLDER,
    FIELD_TRANSIENT,
    FIGURES,
    GAIN_INSTANTS,
    RECTANGLE,
    STRAIGHT,
    Plan,
    build,
    run_plan,
    save_results,
    spec,
)

SHORT = {STRAIGHT: "straight line", RECTANGLE: "round rectangle"}
# Paper windows: 0-15 s, 15-25 s (parameters changed), 25-40 s (disturbance on).
W_CHANGE, W_DIST = 1, 2


@dataclass
class Check:
    """One computed check of a claim.

    ``values`` per seed (in ``unit``); ``passes(v)`` the threshold, written out in
    ``threshold``; the check passes when every seed's value meets it.
    """

    claim: int
    text: str
    metric: str
    threshold: str
    unit: str
    values: np.ndarray
    passes: object

    @property
    def passed(self) -> bool:
        v = np.asarray(self.values, float)
        return (
            bool(len(v)) and bool(np.all(np.isfinite(v))) and all(bool(self.passes(x)) for x in v)
        )

    @property
    def verdict(self) -> str:
        return "PASS" if self.passed else "FAIL"


def spread(values, digits: int = 2) -> str:
    """``median [min, max]`` of per-seed values (one seed: the value)."""
    v = np.asarray(values, float)
    if not len(v):
        return "n/a"

    def fmt(x: float) -> str:
        text = f"{x:.{digits}f}"
        return text[1:] if text.startswith("-") and float(text) == 0 else text  # no "-0.00"

    if len(v) == 1:
        return fmt(v[0])
    return f"{fmt(np.median(v))} [{fmt(v.min())}, {fmt(v.max())}]"


def _per_seed(rows: list[dict]) -> list[dict]:
    return sorted(rows, key=lambda r: r["seed"])


def _vals(results, key, fn) -> np.ndarray:
    return np.array([fn(r["stats"]) for r in _per_seed(results[key])], float)


def field_rows(results, ctrl: str) -> list[dict]:
    """Per-seed field results of ``ctrl``: seed 0 from the Fig. 8 run, then the other seeds."""
    rows = [results[("field", ctrl)]]
    rows += results.get(("field-seeds", ctrl), [])
    return _per_seed(rows)


def evaluate_claims(results: dict, plan: Plan) -> list[Check]:
    """The checks of the paper's four claims from the runs' numbers."""
    checks: list[Check] = []
    mm = 1000.0

    def rms(w):
        return lambda s: s["windows_position_rms"][w] * mm

    # 1. Nominal: both track; ASMDC's heading error at the rectangle's corners is smaller.
    for name in (STRAIGHT, RECTANGLE):
        for ctrl in ("smdc", "asmdc"):
            checks.append(
                Check(
                    1,
                    f"nominal: {ctrl.upper()} tracks the {SHORT[name]}",
                    f"position error RMS 25-40 s, {ctrl}, nominal",
                    "< 5 mm",
                    "mm",
                    _vals(results, ("paper", name, ctrl, "nominal"), rms(W_DIST)),
                    lambda v: v < 5.0,
                )
            )
    h_a = _vals(
        results, ("paper", RECTANGLE, "asmdc", "nominal"), lambda s: s["heading_max_after10_deg"]
    )
    h_s = _vals(
        results, ("paper", RECTANGLE, "smdc", "nominal"), lambda s: s["heading_max_after10_deg"]
    )
    checks.append(
        Check(
            1,
            "nominal: ASMDC has the smaller heading error at the round rectangle's corners",
            "peak absolute heading error after 10 s, ASMDC / SMDC (round rectangle, nominal)",
            "< 1",
            "ratio",
            h_a / h_s,
            lambda v: v < 1.0,
        )
    )

    # 2. The parameter change at 15 s: slight effect on SMDC, almost none on ASMDC.
    def change_effect(name, ctrl):
        d = _vals(results, ("paper", name, ctrl, "disturbed"), rms(W_CHANGE))
        n = _vals(results, ("paper", name, ctrl, "nominal"), rms(W_CHANGE))
        return d - n

    for name in (STRAIGHT, RECTANGLE):
        checks.append(
            Check(
                2,
                f"parameter change: slight effect on SMDC ({SHORT[name]})",
                "position error RMS 15-25 s, changed minus nominal, SMDC",
                "< 10 mm",
                "mm",
                change_effect(name, "smdc"),
                lambda v: v < 10.0,
            )
        )
        checks.append(
            Check(
                2,
                f"parameter change: almost no effect on ASMDC ({SHORT[name]})",
                "position error RMS 15-25 s, changed minus nominal, ASMDC",
                "< 1 mm",
                "mm",
                change_effect(name, "asmdc"),
                lambda v: v < 1.0,
            )
        )
    e_a, e_s = change_effect(RECTANGLE, "asmdc"), change_effect(RECTANGLE, "smdc")
    checks.append(
        Check(
            2,
            "parameter change: ASMDC much less affected than SMDC (round rectangle)",
            "increase of position error RMS 15-25 s, ASMDC / SMDC",
            "< 0.5",
            "ratio",
            np.divide(e_a, e_s, out=np.full_like(e_a, np.nan), where=e_s > 0),
            lambda v: v < 0.5,
        )
    )

    # 3. Disturbance from 25 s: SMDC degrades sharply, ASMDC keeps tracking, gains settle.
    for name in (STRAIGHT, RECTANGLE):
        s_d = _vals(results, ("paper", name, "smdc", "disturbed"), rms(W_DIST))
        a_d = _vals(results, ("paper", name, "asmdc", "disturbed"), rms(W_DIST))
        checks.append(
            Check(
                3,
                f"disturbance: SMDC degrades sharply against ASMDC ({SHORT[name]})",
                "position error RMS 25-40 s, SMDC / ASMDC (disturbed)",
                ">= 5",
                "ratio",
                np.divide(s_d, a_d, out=np.full_like(s_d, np.inf), where=a_d > 0),
                lambda v: v >= 5.0,
            )
        )
        checks.append(
            Check(
                3,
                f"disturbance: ASMDC keeps tracking ({SHORT[name]})",
                "position error RMS 25-40 s, ASMDC (disturbed)",
                "< 5 mm",
                "mm",
                a_d,
                lambda v: v < 5.0,
            )
        )
        checks.append(
            Check(
                3,
                f"disturbance: the adaptive gains settle to finite values ({SHORT[name]})",
                "growth of max(c1, c2) over the last 5 s, % of its final value (disturbed)",
                "< 5 %",
                "%",
                _vals(
                    results,
                    ("paper", name, "asmdc", "disturbed"),
                    lambda s: 100.0 * s["c_growth_last5"],
                ),
                lambda v: v < 5.0,
            )
        )

    # 4. Field (camera in the loop): kinematic-only worst at the corners, SMDC better, ASMDC
    # best.
    if plan.field:
        corner = {
            c: np.array([r["stats"]["corner_position_rms"] * mm for r in field_rows(results, c)])
            for c in FIELD_CONTROLLERS
        }
        window = f"{FIELD_TRANSIENT:g}-{plan.claim_duration:g} s"
        checks.append(
            Check(
                4,
                "field: SMDC tracks the corners better than the kinematic controller alone",
                f"position error RMS on the corner arcs, {window}, SMDC / kinematic-pi",
                "< 1",
                "ratio",
                corner["smdc"] / corner["kinematic-pi"],
                lambda v: v < 1.0,
            )
        )
        checks.append(
            Check(
                4,
                "field: ASMDC tracks the corners best",
                f"position error RMS on the corner arcs, {window}, ASMDC / SMDC",
                "< 1",
                "ratio",
                corner["asmdc"] / corner["smdc"],
                lambda v: v < 1.0,
            )
        )
        checks.append(
            Check(
                4,
                "field: ASMDC tracks the corners best",
                f"position error RMS on the corner arcs, {window}, ASMDC / kinematic-pi",
                "< 1",
                "ratio",
                corner["asmdc"] / corner["kinematic-pi"],
                lambda v: v < 1.0,
            )
        )
    return checks


# -- open questions -------------------------------------------------------------------------


def k_sweep(results: dict, plan: Plan) -> dict:
    """SMDC's 25-40 s position error RMS against K (per scenario), beside ASMDC's, mm."""
    out = {}
    for name in (STRAIGHT, RECTANGLE):
        bound = max(build(spec(name, "smdc", "disturbed")).selected_condition().disturbance.bound)
        rows = []
        for k in plan.k_values:
            rows.append(
                {
                    "K": k,
                    "ratio": k / bound,
                    "rms": _vals(
                        results,
                        ("k", name, k),
                        lambda s: s["windows_position_rms"][W_DIST] * 1000.0,
                    ),
                    "torque": _vals(results, ("k", name, k), lambda s: s["peak_torque"]),
                }
            )
        asmdc = _vals(
            results,
            ("paper", name, "asmdc", "disturbed"),
            lambda s: s["windows_position_rms"][W_DIST] * 1000.0,
        )
        match = next((r["K"] for r in rows if np.median(r["rms"]) <= np.median(asmdc)), None)
        out[name] = {"bound": bound, "rows": rows, "asmdc": asmdc, "match": match}
    return out


def c0_rho(results: dict, plan: Plan) -> list[dict]:
    rows = []
    for c0 in plan.c0_values:
        for rho in plan.rho_values:
            key = ("c0rho", c0, rho)
            rows.append(
                {
                    "c0": c0,
                    "rho": rho,
                    "rms": _vals(results, key, lambda s: s["windows_position_rms"][W_DIST] * 1000),
                    "rms_change": _vals(
                        results, key, lambda s: s["windows_position_rms"][W_CHANGE] * 1000
                    ),
                    "heading": _vals(results, key, lambda s: s["heading_max_after10_deg"]),
                    "torque": _vals(results, key, lambda s: s["peak_torque"]),
                    "c_final": _vals(results, key, lambda s: max(s["c_final"])),
                }
            )
    return rows


def plot_k_sweep(path: Path, sweep: dict) -> None:
    fig = Figure(figsize=(11, 4.2))
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 2)
    fig.subplots_adjust(left=0.085, right=0.98, bottom=0.14, top=0.80, wspace=0.25)
    fig.suptitle("SMDC against ASMDC as K varies (disturbed condition, 25-40 s)", fontsize=12)
    for ax, (name, sw) in zip(axes, sweep.items(), strict=True):
        x = np.array([r["ratio"] for r in sw["rows"]])
        med = np.array([np.median(r["rms"]) for r in sw["rows"]])
        lo = np.array([r["rms"].min() for r in sw["rows"]])
        hi = np.array([r["rms"].max() for r in sw["rows"]])
        ax.errorbar(
            x,
            med,
            yerr=[med - lo, hi - med],
            color="C0",
            marker="o",
            ms=4,
            capsize=3,
            label="SMDC (median, range over seeds)",
        )
        a = np.median(sw["asmdc"])
        ax.axhline(a, color="C3", lw=1.2, label=f"ASMDC (default gains): {a:.2f} mm")
        ax.set_yscale("log")
        ax.set(
            xlabel=f"K / disturbance bound ({sw['bound']:g})",
            ylabel="position error RMS 25-40 s (mm)",
        )
        ax.set_title(SHORT[name], fontsize=10, pad=22)
        ax.grid(alpha=0.3, which="both")
        ax.legend(
            loc="lower left",
            bbox_to_anchor=(0.0, 1.0),
            ncol=2,
            fontsize=7,
            frameon=False,
            borderaxespad=0.1,
        )
    fig.savefig(path, dpi=100)


def plot_c0_rho(path: Path, rows: list[dict], plan: Plan) -> None:
    fig = Figure(figsize=(11, 4.2))
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 2)
    fig.subplots_adjust(left=0.085, right=0.98, bottom=0.14, top=0.80, wspace=0.25)
    fig.suptitle("ASMDC: effect of c(0) and rho (round rectangle, disturbed)", fontsize=12)
    for i, c0 in enumerate(plan.c0_values):
        mine = [r for r in rows if r["c0"] == c0]
        rho = [r["rho"] for r in mine]
        axes[0].plot(
            rho,
            [np.median(r["rms"]) for r in mine],
            marker="o",
            ms=4,
            color=f"C{i}",
            label=f"c(0) = {c0:g}",
        )
        axes[1].plot(
            rho,
            [np.median(r["torque"]) for r in mine],
            marker="o",
            ms=4,
            color=f"C{i}",
            label=f"c(0) = {c0:g}",
        )
    for ax, ylabel in (
        (axes[0], "position error RMS 25-40 s (mm)"),
        (axes[1], "peak torque (N m)"),
    ):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set(xlabel="rho (both channels)", ylabel=ylabel)
        ax.grid(alpha=0.3, which="both")
        ax.legend(
            loc="lower left",
            bbox_to_anchor=(0.0, 1.0),
            ncol=4,
            fontsize=7,
            frameon=False,
            borderaxespad=0.1,
        )
    fig.savefig(path, dpi=100)


# -- the report -------------------------------------------------------------------------------


def _gain_text(gains: dict) -> str:
    parts = []
    for k, v in sorted(gains.items()):
        if isinstance(v, list | tuple):
            v = "(" + ", ".join(f"{x:g}" for x in v) + ")"
        elif isinstance(v, float):
            v = f"{v:g}"
        parts.append(f"{k} = {v}")
    return ", ".join(parts)


def write_report(
    out: Path, plan: Plan, results: dict, wall_time: float, workers: int | None = None
) -> list[Check]:
    """Write ``out/REPORT.md`` (and the open questions' figures); returns the checks."""
    checks = evaluate_claims(results, plan)
    sweep = k_sweep(results, plan)
    grid = c0_rho(results, plan)
    plot_k_sweep(out / "k-sweep.png", sweep)
    plot_c0_rho(out / "c0-rho.png", grid, plan)
    seeds = ", ".join(str(s) for s in plan.seeds)
    rect = build(spec(RECTANGLE, "asmdc", "disturbed"))
    smdc_gains = rect.make_controller("smdc").gains()
    asmdc_gains = rect.make_controller("asmdc").gains()
    dist = rect.selected_condition().disturbance
    L = []
    L += [
        "# Reproducing Chen, Li, Yeh and Chang (2009): figures and claims",
        "",
        f"Generated by `wmrlab reproduce{' --quick' if plan.quick else ''}"
        f"{'' if plan.quick or len(plan.seeds) == 3 else f' --seeds {len(plan.seeds)}'}` "
        f"over {len(plan.seeds)} seed(s) ({seeds}); {wall_time:.0f} s of wall time"
        + (f" on {workers} worker process(es)" if workers else "")
        + ". Every number and "
        "verdict below is computed from the runs in this folder.",
        "",
        "## What was run",
        "",
        "- Simulations (ideal sensing, 1 kHz robot controller): the paper's straight line and "
        "round rectangle, 40 s, conditions *nominal* and *disturbed* (true mass 4 -> 6 kg and "
        "inertia 2.5 -> 5 kg m^2 at 15 s; from 25 s a random disturbance, each component drawn "
        f"{dist.distribution} in [-bound, bound] and held {dist.hold * 1000:g} ms, bound 6 on "
        "the straight line and 8 on the round rectangle, in nu' units m/s^2, rad/s^2).",
        f"- Gains (the paper does not give them): SMDC {_gain_text(smdc_gains)}; ASMDC "
        f"{_gain_text(asmdc_gains)}.",
    ]
    if plan.field:
        fs = build(spec(FIELD, "asmdc"))
        L += [
            f"- Field experiment: `{FIELD}` with the overhead camera and the vision pipeline in "
            f"the loop ({fs.camera.true.width}x{fs.camera.true.height} at "
            f"{fs.camera.true.fps} fps, vision latency, radio latency and losses), "
            f"nominal, {plan.field_duration:g} s for the figures (seed {plan.seeds[0]}); the "
            f"field claim is measured on {FIELD_TRANSIENT:g}-{plan.claim_duration:g} s of "
            "every seed's run (a longer run's start is the same run: the random streams do "
            "not depend on the duration).",
        ]
    L += [
        "- Seeds: the random streams (disturbance draw, camera noise and drops, vision and "
        "radio latency, radio losses) are derived from the seed alone, so all controllers "
        "of a comparison see the same draws.",
        "",
        "## The paper's claims",
        "",
        "A check passes when its threshold holds in every seed. Values: median [min, max] over "
        "the seeds.",
        "",
        "| # | claim | metric | threshold | value | verdict |",
        "|---|---|---|---|---|---|",
    ]
    for c in checks:
        L.append(
            f"| {c.claim} | {c.text} | {c.metric} | {c.threshold} | "
            f"{spread(c.values)} {c.unit} | **{c.verdict}** |"
        )
    n_pass = sum(c.passed for c in checks)
    L += ["", f"{n_pass} of {len(checks)} checks pass.", ""]
    L += [
        "Metrics: position error is the distance from the reference point, sqrt(e1^2 + e2^2); "
        "heading error |e3|. Windows: 0-15 s (start transient), 15-25 s (after the parameter "
        "change), 25-40 s (with the disturbance). The corner arcs of the field path are the "
        "samples where the reference turns (omega_r != 0).",
        "",
        "## Figures",
        "",
    ]
    if plan.figures:
        for folder, _, _, caption in FIGURES:
            L += [
                f"### {caption}",
                "",
                f"![{caption}]({folder}/comparison.png)",
                "",
                f"Table: [{folder}/comparison.md]({folder}/comparison.md).",
                "",
            ]
    if plan.field:
        L += [
            f"### Fig. 8: field round rectangle, camera in the loop ({plan.field_duration:g} s)",
            "",
            f"![Fig. 8 panels]({FIELD_FOLDER}/comparison.png)",
            "",
            f"Table: [{FIELD_FOLDER}/comparison.md]({FIELD_FOLDER}/comparison.md). The "
            f"overlay videos tiled side by side: `{FIELD_FOLDER}/comparison.mp4`.",
            "",
            "Stroboscopic pictures (the robot at 28 instants over the run, over the empty "
            "field; red: the reference path):",
            "",
        ]
        names = {
            "kinematic-pi": "(b) kinematic controller only (kinematic-pi)",
            "smdc": "(c) SMDC",
            "asmdc": "(d) ASMDC",
        }
        for c in FIELD_CONTROLLERS:
            L += [f"{names[c]}:", "", f"![{names[c]}]({FIELD_FOLDER}/composite-{c}.png)", ""]

    # Open questions.
    L += [
        "## What the paper leaves open, measured",
        "",
        "### SMDC against ASMDC as K varies",
        "",
        "SMDC with K = (k, k), disturbed condition, position error RMS 25-40 s (mm; median "
        "[range]) and peak torque (N m), beside ASMDC with its default gains.",
        "",
        "![K sweep](k-sweep.png)",
        "",
    ]
    for name, sw in sweep.items():
        L += [
            f"{SHORT[name].capitalize()} (disturbance bound {sw['bound']:g}): ASMDC "
            f"{spread(sw['asmdc'])} mm. "
            + (
                f"SMDC matches or beats it from K = {sw['match']:g} "
                f"(K / bound = {sw['match'] / sw['bound']:.2f}) in this sweep."
                if sw["match"] is not None
                else f"SMDC does not reach it within the sweep (K up to {plan.k_values[-1]:g})."
            ),
            "",
            "| K | K / bound | SMDC RMS 25-40 s (mm) | SMDC peak torque (N m) |",
            "|---:|---:|---:|---:|",
        ]
        for r in sw["rows"]:
            L.append(
                f"| {r['K']:g} | {r['ratio']:.2f} | {spread(r['rms'])} | {spread(r['torque'])} |"
            )
        L.append("")
    L += [
        "### The effect of c(0) and rho",
        "",
        "ASMDC on the round rectangle, disturbed, c(0) and rho set on both channels (other "
        "gains the defaults).",
        "",
        "![c(0) and rho](c0-rho.png)",
        "",
        "| c(0) | rho | RMS 15-25 s (mm) | RMS 25-40 s (mm) | peak heading error after "
        "10 s (deg) | peak torque (N m) | final max(c1, c2) |",
        "|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in grid:
        L.append(
            f"| {r['c0']:g} | {r['rho']:g} | {spread(r['rms_change'])} | "
            f"{spread(r['rms'])} | {spread(r['heading'])} | {spread(r['torque'])} | "
            f"{spread(r['c_final'], 1)} |"
        )
    L.append("")
    if plan.field:
        L += _adaptation_section(results, plan)
    L += _notes(checks, plan)
    (out / "REPORT.md").write_text("\n".join(L) + "\n")
    return checks


def _adaptation_section(results: dict, plan: Plan) -> list[str]:
    L = [
        f"### The paper's adaptation law beside the default one ({plan.field_duration:g} s "
        "field runs)",
        "",
        "ASMDC in the field round rectangle with the camera in the loop, nominal, seed "
        f"{plan.seeds[0]}. Variants:",
        "",
    ]
    for label, _, desc in results["adaptation_variants"]:
        L.append(f"- `{label}`: {desc}.")
    L += ["", f"![adaptation laws]({ADAPTATION_FOLDER}/comparison.png)", ""]
    rows = []
    for label, _, _folder in results["adaptation_runs"]:
        # A variant equal to Fig. 8's ASMDC is that run.
        rows.append((label, results.get(("adaptation", label), results[("field", "asmdc")])))
    instants = [
        f"{t:g}" for t in GAIN_INSTANTS if any(f"{t:g}" in r["stats"]["c_at"] for _, r in rows)
    ]
    last = rows[0][1]["metrics"]["windows"][-1]
    window = f"{last['t0']:g}-{last['t1']:g} s"
    L += [
        "| variant | "
        + "".join(f"c1, c2 at {t} s | " for t in instants)
        + f"final c1, c2 | peak torque after {FIELD_TRANSIENT:g} s (N m) | "
        f"position RMS {window} (mm) |",
        "|---|" + "---:|" * (len(instants) + 3),
    ]
    for label, r in rows:
        s = r["stats"]
        cells = []
        for t in instants:
            c = s["c_at"].get(t)
            cells.append("n/a" if c is None else f"{c[0]:.1f}, {c[1]:.1f}")
        cf = s["c_final"]
        w = r["metrics"]["windows"][-1]
        L.append(
            f"| {label} | "
            + "".join(f"{c} | " for c in cells)
            + f"{cf[0]:.1f}, {cf[1]:.1f} | {s['peak_torque_after_transient']:.2f} | "
            f"{w['position_rms'] * 1000:.2f} |"
        )
    L.append("")
    return L


def _notes(checks: list[Check], plan: Plan) -> list[str]:
    failed = [c for c in checks if not c.passed]
    L = ["## Reading the verdicts", ""]
    if not failed:
        L.append("Every check passes on this platform.")
    else:
        L.append("The checks that fail on this platform (measured, not adjusted):")
        L.append("")
        for c in failed:
            L.append(
                f"- claim {c.claim}, {c.text}: {c.metric} = {spread(c.values)} {c.unit}, "
                f"threshold {c.threshold}."
            )
    if plan.quick:
        L += [
            "",
            "This is a `--quick` report: one seed, short field runs, coarse sweeps. "
            "Its numbers are not the reproduction's; run `wmrlab reproduce` for those.",
        ]
    return L + [""]


def report_links(path: Path) -> list[str]:
    """The relative link targets of a Markdown file (``[..](x)`` and ``![..](x)``)."""
    import re

    return re.findall(r"\]\(([^)\s]+)\)", path.read_text())


def reproduce(out: Path, plan: Plan, executor, log=print, workers: int | None = None) -> list:
    """Run the plan into ``out`` and write the report; returns the evaluated checks."""
    t0 = time.perf_counter()
    results = run_plan(out, plan, executor, log)
    save_results(out / "results.json", results)
    return write_report(out, plan, results, wall_time=time.perf_counter() - t0, workers=workers)
