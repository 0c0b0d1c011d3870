"""wmrlab reproduce: the figure set, a report whose verdicts are computed, links that resolve."""

from __future__ import annotations

import dataclasses
import json
import re

import pytest

from wmrlab.experiments.cli.main import main
from wmrlab.experiments.outputs.folder import MARKER
from wmrlab.experiments.studies.report import evaluate_claims, report_links
from wmrlab.experiments.studies.reproduce import (
    FIELD_CONTROLLERS,
    FIGURES,
    InlineExecutor,
    load_results,
    make_plan,
    run_plan,
    save_results,
)

# Whole CLI runs (shared module fixtures): left out of the fast subset.
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("rep") / "quick"
    assert main(["reproduce", "--quick", "--out", str(out), "--quiet"]) == 0
    return out


@pytest.mark.slow
def test_quick_reproduce_writes_every_figure(quick):
    for folder, *_ in FIGURES:
        assert (quick / folder / "comparison.png").stat().st_size > 50_000, folder
        for ctrl in ("smdc", "asmdc"):
            assert (quick / folder / ctrl / "timeseries.csv").is_file()
            assert json.loads((quick / folder / ctrl / MARKER).read_text())["command"] == "run"
    for ctrl in FIELD_CONTROLLERS:
        assert (quick / "fig8-field" / f"composite-{ctrl}.png").stat().st_size > 50_000
        assert (quick / "fig8-field" / ctrl / "overlay.mp4").is_file()
    assert (quick / "fig8-field" / "comparison.mp4").stat().st_size > 10_000
    for name in ("k-sweep.png", "c0-rho.png", "adaptation/comparison.png", "results.json"):
        assert (quick / name).stat().st_size > 20_000, name
    assert json.loads((quick / MARKER).read_text())["command"] == "reproduce"


def test_report_links_resolve_and_every_figure_is_embedded(quick):
    report = quick / "REPORT.md"
    links = report_links(report)
    assert links
    for link in links:
        assert not link.startswith(("/", "http")), link  # relative links only
        assert (quick / link).is_file(), link
    embedded = set(re.findall(r"!\[[^\]]*\]\(([^)]+)\)", report.read_text()))
    pngs = {p.relative_to(quick).as_posix() for p in quick.glob("*.png")}
    pngs |= {p.relative_to(quick).as_posix() for p in quick.glob("*/comparison.png")}
    pngs |= {p.relative_to(quick).as_posix() for p in quick.glob("fig8-field/composite-*.png")}
    assert pngs <= embedded


def test_report_table_has_a_verdict_per_claim(quick):
    text = (quick / "REPORT.md").read_text()
    section = text.split("## The paper's claims", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in section.splitlines() if re.match(r"\| [1-4] \|", line)]
    claims = {int(r.split("|")[1]) for r in rows}
    assert claims == {1, 2, 3, 4}
    for r in rows:
        cells = [c.strip() for c in r.strip("|").split("|")]
        assert len(cells) == 6, r  # no stray "|" inside a cell
        assert cells[-1] in ("**PASS**", "**FAIL**")


def _claims_plan(**overrides):
    plan = make_plan(1, quick=True)
    return dataclasses.replace(
        plan,
        field=False,
        figures=False,
        k_values=(2.0,),
        c0_values=(2.0,),
        rho_values=(50.0,),
        overrides=overrides,
    )


def _verdicts(tmp_path, plan):
    results = run_plan(tmp_path, plan, InlineExecutor(), log=lambda line: None)
    checks = {(c.claim, c.text): c for c in evaluate_claims(results, plan)}
    # results.json keeps every number the verdicts come from.
    save_results(tmp_path / "results.json", results)
    again = evaluate_claims(load_results(tmp_path / "results.json"), plan)
    assert [(c.claim, c.text, list(c.values)) for c in again] == [
        (c.claim, c.text, list(c.values)) for c in checks.values()
    ]
    return checks


@pytest.mark.slow
def test_a_weakened_asmdc_flips_its_verdicts_to_fail(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    normal = _verdicts(tmp_path / "a", _claims_plan())
    # Adaptation almost off and no initial estimate: ASMDC is the computed-torque law.
    weak = _verdicts(tmp_path / "b", _claims_plan(asmdc={"rho": [1e-3, 1e-3], "c0": [0, 0]}))
    assert normal.keys() == weak.keys()
    for key in [
        (3, "disturbance: ASMDC keeps tracking (round rectangle)"),
        (3, "disturbance: SMDC degrades sharply against ASMDC (round rectangle)"),
        (2, "parameter change: almost no effect on ASMDC (round rectangle)"),
    ]:
        assert normal[key].verdict == "PASS", key
        assert weak[key].verdict == "FAIL", key
    # The weakened ASMDC's 25-40 s error is the measured value behind the verdict.
    key = (3, "disturbance: ASMDC keeps tracking (round rectangle)")
    assert weak[key].values[0] > 5.0 > normal[key].values[0]
    # SMDC's own checks do not depend on the ASMDC's gains.
    key = (1, "nominal: SMDC tracks the round rectangle")
    assert weak[key].values[0] == normal[key].values[0]
