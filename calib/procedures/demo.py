"""`calib demo`: truss-loads, ft-matrix, fit-temperature, check-joints, ft-insitu and payload on the
shipped datasets, and an index page linking their reports."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

from .. import progress
from ..resources import datasets_dir
from . import Outcome


# Why the shipped data fail where they do, per failed check: they were made to
# (datasets/README.md). The index explains each check that failed, and says so of one
# not listed here.
EXPECTED_FAILURES = {
    "fit-temperature": {
        "ft/ch4 compensation feasible": "ft/ch4 cannot be compensated (its gauges' alpha ratio 1.02 is below their "
                                        "resistance ratio 1.05)",
        "joint_elbow/bridge sg2 hysteresis": "gauge sg2 of the elbow sensor reads 0.15 C high on the down leg",
        "joint_elbow/bridge residual drift peak-to-peak": "that hysteresis leaves the elbow bridge bowing about "
                                                          "550 uV/V over the sweep",
    },
    "check-joints": {
        "elbow RMS error": "the elbow has a 0.6 N m stiction band (RMS error above 0.3 N m)",
        "shoulder_yaw gain error": "an unmodelled 0.12 kg payload on the forearm shows as a 9 % gain error of the "
                                   "shoulder yaw",
        "elbow gain error": "the elbow's own gain is 1.04, and the same payload adds 9 % to its torque: a 13 % "
                            "gain error against the 5 % limit",
    },
}


def why_failed(procedure: str, failed_checks: list[str]) -> tuple[str, ...]:
    """The index's "why" of a procedure whose `failed_checks` (names) failed: one line per
    check, its reason, or that the shipped data were not made to fail it."""
    reasons = EXPECTED_FAILURES.get(procedure, {})
    return tuple(f"{name}: {reasons.get(name, 'NOT expected of the shipped data')}" for name in failed_checks)


def _failed_checks(result_json: Path) -> list[str]:
    import json

    return [check["name"] for check in json.loads(result_json.read_text(encoding="utf-8"))["checks"]
            if not check["pass"]]


DEMO_FOLDERS = ("truss", "ft-matrix", "fit-temperature", "check-joints", "ft-insitu", "payload")


def run_demo(out_dir: Path = Path("reports"), on_line: Callable[[str], None] | None = None) -> Outcome:
    """Run each procedure of DEMO_FOLDERS on the shipped data into `out_dir`, then write index.html.

    The demo is one transaction: every procedure writes into one staging folder, and only
    when all of them and index.html are written do its folders and index.html replace
    their namesakes in `out_dir` (:func:`calib.files.staged_output` with merge). A demo
    killed half-way leaves `out_dir` as it was; other files in it (such as the repository's
    reports/README.md) stay. `on_line`, when given, receives each procedure's verdict line
    as soon as it finishes; the lines naming files come once they are in `out_dir`. The
    demo exits 0 once every report is written: the failures
    of the shipped data are on purpose (EXPECTED_FAILURES).
    """
    from ..files import check_output_folder, output_target, staged_output

    out_dir = Path(out_dir)
    target = output_target(out_dir)
    for name in DEMO_FOLDERS:  # before any work: the folders the demo replaces must be calib's
        folder = target / name
        if folder.is_dir() and not (name == "truss" and _older_truss_folder(folder)):
            check_output_folder(folder, [])
    lines: list[str] = []
    say = on_line or lines.append
    staged_output(out_dir, [], lambda stage: _demo_into(Path(stage), say), merge=True)
    say(f"truss-loads: wrote {out_dir / 'truss' / 'loads.csv'} from truss_icub_v3.yaml")  # once in place
    say(f"wrote {out_dir / 'index.html'}")
    return Outcome(exit_code=0, lines=tuple(lines), out_dir=out_dir, report=out_dir / "index.html")


def _older_truss_folder(folder: Path) -> bool:
    """A truss/ folder written by a calib demo before manifests: loads.csv alone."""
    return sorted(p.name for p in folder.iterdir()) == ["loads.csv"]


def _demo_into(stage: Path, say: Callable[[str], None]) -> Outcome:
    """The demo written into `stage`; `say` gets each procedure's verdict line."""
    from ..files import staged_output
    from ..report import INDEX_LINK, IndexEntry, render_index
    from .check_joints import CheckJointsRequest, run_check_joints
    from .fit_temperature import FitTemperatureRequest, run_fit_temperature
    from .ft_insitu import InsituOptions, InsituRequest, run_ft_insitu
    from .ft_matrix import FtMatrixRequest, run_ft_matrix, run_truss_loads
    from .payload import PayloadRequest, run_payload
    from .robot_options import RobotOptions

    data = datasets_dir()
    archive = data / "ft" / "workbench"
    insitu_data = data / "insitu"
    steps = [
        ("ft-matrix", lambda: run_ft_matrix(FtMatrixRequest(workbench_dir=archive,
                                                            prior_path=archive / "calibrationDataSIM.dat"),
                                            out_dir=stage / "ft-matrix")),
        ("fit-temperature", lambda: run_fit_temperature(FitTemperatureRequest(data / "thermal" / "sweep.csv"),
                                                        out_dir=stage / "fit-temperature")),
        ("check-joints", lambda: run_check_joints(CheckJointsRequest(data / "joints" / "sweeps.csv"),
                                                  out_dir=stage / "check-joints")),
        ("ft-insitu", lambda: run_ft_insitu(InsituRequest(
            log_path=insitu_data / "log.csv", prior_path=insitu_data / "matrix_PRIOR.txt",
            payloads_path=insitu_data / "payloads.yaml", serial="SN000",
            options=InsituOptions(temperature=True, lambda_sweep=True)), out_dir=stage / "ft-insitu")),
        ("payload", lambda: run_payload(PayloadRequest(
            bags=(data / "payload" / "bag",),
            robot=RobotOptions(urdf=data / "payload" / "panda.urdf", sensor_frame="panda_link8")),
            out_dir=stage / "payload")),
    ]
    truss_yaml = data / "ft" / "truss_icub_v3.yaml"
    staged_output(stage / "truss", [], lambda folder: run_truss_loads(truss_yaml, Path(folder) / "loads.csv"))

    entries = []
    token = INDEX_LINK.set("../index.html")  # every report of the demo links back to index.html
    try:
        for name, step in progress.track(steps, "Demo (procedures)"):
            outcome = step()
            failed = [] if outcome.passed else _failed_checks(stage / name / "result.json")
            on_purpose = bool(failed) and all(check in EXPECTED_FAILURES.get(name, {}) for check in failed)
            say(f"{name}: {'PASS' if outcome.passed else 'FAIL'}: {outcome.summary}"
                + (" (on purpose, see index.html)" if on_purpose else ""))
            entries.append(IndexEntry(
                title=outcome.title or name,
                href=str(outcome.report.relative_to(stage)) if outcome.report else "",
                passed=outcome.passed,
                summary=outcome.summary,
                note=("On purpose:" if on_purpose else "Not all on purpose:") if failed else "",
                reasons=why_failed(name, failed),
            ))
    finally:
        INDEX_LINK.reset(token)
    render_index(entries, stage / "index.html")
    return Outcome(exit_code=0, lines=(), out_dir=stage)
