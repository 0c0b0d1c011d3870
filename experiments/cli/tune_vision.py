"""``wmrlab tune-vision``: choose detector settings on a rendered validation set.

    wmrlab tune-vision [--frames N] [--candidates N] [--seed N] [--camera CAMERA.toml]
                       [--interlaced] [--marker-...] [--stage-frame K] [--out DIR] [--force]
                       [--quiet]

Renders ``--frames`` frames across the field (positions, headings, speeds 0-1 m/s with a
1/60 s exposure, lighting, noise 2-5 grey levels), evaluates ``--candidates`` detector settings
(the defaults, OpenCV-like settings and a seeded sample of the grid in
:data:`wmrlab.experiments.studies.tune_vision.SEARCH_SPACE`), prints the table and the Pareto-best
candidates, and writes into ``--out``:

- ``params.toml``: the chosen settings (``wmrlab locate --params``, ``wmrlab run --params``);
- ``candidates.csv``: every candidate's figures and settings;
- ``stages/{threshold,candidates,rejected,final}.png``: the detection stages of frame
  ``--stage-frame`` with the chosen settings.

The folder is assembled in a temporary folder next to it and renamed at the end, so an error
leaves nothing half-written. The default run (120 frames, 48 candidates) takes under a
minute on two cores.
"""

from __future__ import annotations

import csv
import io
import math
import sys
import time
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from wmrlab.experiments.cli.args import nonneg_int, positive_int
from wmrlab.experiments.cli.locate import (
    add_marker_arguments,
    check_marker_below,
    marker_from_args,
    read_camera,
)
from wmrlab.experiments.errors import ScenarioError
from wmrlab.experiments.outputs.folder import OutputFolder, unique_default
from wmrlab.vision.camera import default_camera
from wmrlab.vision.detect import MarkerDetector, detection_stages
from wmrlab.vision.params import params_to_toml

#: Most validation frames (kept in memory, about 0.35 MB each at 720x480) and candidates.
MAX_FRAMES, MAX_CANDIDATES = 5000, 2000


def register(sub) -> None:
    p = sub.add_parser("tune-vision", help="tune the detector settings on rendered frames")
    p.add_argument("--frames", type=positive_int, default=120, help="validation frames to render")
    p.add_argument(
        "--candidates", type=positive_int, default=48, help="detector settings to evaluate"
    )
    p.add_argument("--seed", type=nonneg_int, default=0, help="random seed (an integer >= 0)")
    p.add_argument(
        "--camera",
        type=Path,
        help="camera description to render and measure with (default: the default camera)",
    )
    p.add_argument(
        "--interlaced", action="store_true", help="render interlaced frames (DV-like fields)"
    )
    add_marker_arguments(p)
    p.add_argument(
        "--stage-frame", type=int, default=0, help="validation frame whose stages are saved"
    )
    p.add_argument("--out", type=Path, help="output folder (default: runs/tune-vision-STAMP)")
    p.add_argument(
        "--force",
        action="store_true",
        help="replace --out if it is a previous `wmrlab tune-vision` output",
    )
    p.add_argument(
        "--estimator",
        default="marker-locator",
        help="pose estimator evaluated with each candidate's settings (a registered name; "
        "--plugin adds yours)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    # Imported here: the renderer is only needed when the command runs, not for `--help`.
    from wmrlab.experiments.studies import tune_vision as tv

    camera = read_camera(args.camera) if args.camera is not None else default_camera()
    marker = marker_from_args(args)
    check_marker_below(camera, marker)
    if args.frames > MAX_FRAMES or args.candidates > MAX_CANDIDATES:
        raise ScenarioError(
            f"--frames {args.frames} / --candidates {args.candidates} is too many, expected at "
            f"most {MAX_FRAMES} frames (they are kept in memory) and {MAX_CANDIDATES} candidates"
        )
    if not 0 <= args.stage_frame < args.frames:
        raise ScenarioError(
            f"--stage-frame {args.stage_frame} is not a frame index, expected 0..{args.frames - 1}"
        )
    out = args.out or unique_default(Path("runs"), f"tune-vision-{time.strftime('%Y%m%d-%H%M%S')}")
    folder = OutputFolder(out, "tune-vision", force=args.force)
    folder.check()
    from wmrlab.experiments.config.vision import EstimatorConfig
    from wmrlab.experiments.sim.estimators import build_estimator

    chosen_estimator = EstimatorConfig(args.estimator)
    build_estimator(chosen_estimator, camera, [marker], None)  # a bad one fails before rendering

    def estimator(cam, markers, params):
        return build_estimator(chosen_estimator, cam, markers, params)

    rng = np.random.default_rng(args.seed)
    candidates = tv.sample_candidates(args.candidates, rng)
    total = args.frames * (1 + len(candidates))
    with tqdm(
        total=total,
        desc="tune-vision",
        unit="frame",
        file=sys.stderr,
        disable=args.quiet,
        leave=False,
    ) as bar:
        frames = tv.make_validation_set(
            camera, args.frames, rng, marker, interlaced=args.interlaced, progress=bar.update
        )
        evaluations = []
        for cand in candidates:
            evaluations.append(
                tv.evaluate(cand, frames, camera, marker, progress=bar.update, estimator=estimator)
            )
    front = tv.pareto_front(evaluations)
    chosen = tv.choose(evaluations)
    stages = detection_stages(
        frames[args.stage_frame].image, MarkerDetector(marker.dictionary, chosen.params)
    )

    print(f"validation set: {len(frames)} frames, {len(candidates)} candidates (* = Pareto-best)")
    print(tv.format_table(evaluations, front))
    print()
    print("Pareto-best candidates:")
    print(tv.format_table(front))
    print()
    print(f"chosen (best goal-normalised score among the Pareto set): {tv.describe(chosen.params)}")
    print(
        f"  detection {100 * chosen.detection_rate:.1f} % ({100 * chosen.roi_rate:.1f} % "
        f"in the ROI), position RMSE "
        f"{1e3 * chosen.position_rmse:.3f} mm, heading RMSE "
        f"{math.degrees(chosen.heading_rmse):.3f} deg, {chosen.roi_ms:.2f} ms ROI, "
        f"{chosen.full_ms:.2f} ms full frame"
    )

    with folder.staging() as tmp:
        _write_outputs(tmp, params_to_toml(chosen.params), _csv(evaluations, front), stages)
    print(f"wrote {out / 'params.toml'}, {out / 'candidates.csv'}, {out / 'stages'}/")
    return 0


def _csv(evaluations, front) -> str:
    buf = io.StringIO()
    keys = list(evaluations[0].params.to_dict())
    writer = csv.writer(buf)
    writer.writerow(
        [
            "index",
            "pareto",
            "detection_rate",
            "roi_rate",
            "full_detection_rate",
            "position_rmse_m",
            "heading_rmse_rad",
            "roi_ms",
            "full_ms",
            *keys,
        ]
    )
    for i, e in enumerate(evaluations):
        d = e.params.to_dict()
        writer.writerow(
            [
                i,
                int(any(e is f for f in front)),
                e.detection_rate,
                e.roi_rate,
                e.full_detection_rate,
                e.position_rmse,
                e.heading_rmse,
                e.roi_ms,
                e.full_ms,
                *(d[k] for k in keys),
            ]
        )
    return buf.getvalue()


def _write_outputs(tmp: Path, params_text: str, csv_text: str, stages) -> None:
    (tmp / "params.toml").write_text(params_text)
    (tmp / "candidates.csv").write_text(csv_text)
    (tmp / "stages").mkdir()
    for name, image in stages.items():
        if not cv2.imwrite(str(tmp / "stages" / f"{name}.png"), image):
            raise OSError(f"cannot write {tmp / 'stages' / name}.png")
