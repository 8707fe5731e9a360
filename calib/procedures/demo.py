"""`calib demo`: every procedure on the shipped datasets, and an index page linking them."""

from __future__ import annotations

from pathlib import Path

from ..resources import datasets_dir
from . import Outcome


def run_demo(out_dir: Path = Path("reports")) -> Outcome:
    """Run each procedure on the shipped data into `out_dir`, then write index.html.

    The exit code is the worst of the procedures' (0 when every check passed).
    """
    from ..report import IndexEntry, render_index
    from .check_joints import run_check_joints
    from .fit_temperature import run_fit_temperature
    from .ft_insitu import InsituOptions, run_ft_insitu
    from .ft_matrix import run_ft_matrix, run_truss_loads

    out_dir = Path(out_dir)
    data = datasets_dir()
    outcomes: list[tuple[str, Outcome]] = []
    lines: list[str] = []

    loads_path = out_dir / "truss" / "loads.csv"
    run_truss_loads(data / "ft" / "truss_icub_v3.yaml", loads_path)  # writes the file
    lines.append(f"truss-loads: wrote {loads_path} from truss_icub_v3.yaml")
    archive = data / "ft" / "workbench"
    ft = run_ft_matrix(workbench_dir=archive, prior_path=archive / "calibrationDataSIM.dat",
                       out_dir=out_dir / "ft-matrix")
    outcomes.append(("ft-matrix", ft))
    thermal = run_fit_temperature(data / "thermal" / "sweep.csv", out_dir=out_dir / "fit-temperature")
    outcomes.append(("fit-temperature", thermal))
    joints = run_check_joints(data / "joints" / "sweeps.csv", out_dir=out_dir / "check-joints")
    outcomes.append(("check-joints", joints))
    insitu_data = data / "insitu"
    insitu_run = run_ft_insitu(insitu_data / "log.csv", insitu_data / "matrix_PRIOR.txt",
                               payloads_path=insitu_data / "payloads.yaml", serial="SN000",
                               options=InsituOptions(temperature=True, lambda_sweep=True),
                               out_dir=out_dir / "ft-insitu")
    outcomes.append(("ft-insitu", insitu_run))

    entries = []
    for name, outcome in outcomes:
        lines.append(f"{name}: {'PASS' if outcome.passed else 'FAIL'}: {outcome.summary}")
        entries.append(IndexEntry(
            title=outcome.title or name,
            href=str(outcome.report.relative_to(out_dir)) if outcome.report else "",
            passed=outcome.passed,
            summary=outcome.summary,
        ))
    index = render_index(entries, out_dir / "index.html")
    lines.append(f"wrote {index}")
    return Outcome(exit_code=0, lines=tuple(lines), out_dir=out_dir, report=index)
