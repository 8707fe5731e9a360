"""The `calib` command line (installed as calib.cli; console script `calib`).

Thin by design: parse the options, call a procedure from :mod:`calib.procedures`, print
what it returns. A :class:`calib.errors.CalibError` becomes one line on stderr and exit
code 2; a procedure's failed validation check is exit code 1. Heavy libraries
(matplotlib, pinocchio) are imported inside the commands so that `calib --help` stays fast.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Annotated, Callable, List, Optional

import typer

from calib.errors import CalibError
from calib.terminal import ProgressBars, escaped, working

class _Command(typer.core.TyperCommand):
    """A command whose usage line reads `calib truss-loads [OPTIONS] TRUSS`: required
    arguments bare, optional ones in [brackets] (typer 0.29 writes `{TRUSS}`)."""

    def collect_usage_pieces(self, ctx) -> list[str]:
        pieces = [self.options_metavar] if self.options_metavar else []
        for param in self.get_params(ctx):
            if isinstance(param, typer.core.TyperArgument):
                shown = param.metavar or (param.name or "").upper()
                name = shown if param.required else f"[{shown}]"
                pieces.append(name + ("..." if param.nargs != 1 else ""))
            else:
                pieces.extend(param.get_usage_pieces(ctx))
        return pieces


class _Group(typer.core.TyperGroup):
    """A group whose command list gives each command's whole first sentence, wrapped
    (click cuts it at 45 characters with "..."). Called without a command, `calib` alone
    prints its help on stdout and exits with 2 (click's code for a missing command): a
    newcomer's first question is what the tool does. A sub-group (`calib firmware`) is a
    usage error of one line naming its commands (ctx.fail: main() adds the --help to see)."""

    def parse_args(self, ctx, args: list[str]) -> list[str]:
        if not args and self.no_args_is_help and not ctx.resilient_parsing:
            if ctx.parent is not None:
                ctx.fail(f"{ctx.command_path} needs a command: {', '.join(self.list_commands(ctx))}")
            typer.echo(ctx.get_help())
            ctx.exit(2)
        return super().parse_args(ctx, args)

    def format_commands(self, ctx, formatter) -> None:
        rows = [(name, command.get_short_help_str(limit=500)) for name in self.list_commands(ctx)
                if (command := self.get_command(ctx, name)) is not None and not command.hidden]
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)


def _show_help(ctx: typer.Context, value: bool) -> None:
    if value and not ctx.resilient_parsing:
        typer.echo(ctx.get_help())
        raise typer.Exit(0)


def _help_option():
    """A group's --help: a plain flag, False when not given. Typer's own is None when not
    given, which it coerces through pydantic (0.2 s to import) on every `calib COMMAND
    --help` and every command run (benchmarks/bench_help.py)."""
    return typer.Option(False, "--help", is_eager=True, callback=_show_help, help="Show this message and exit.")


def _group(show_help: bool = _help_option()) -> None:
    """The callback of the sub-apps (`simulate`, `firmware`): only their --help."""


def _typer(help_text: str) -> typer.Typer:
    """One app or sub-app. Help is rendered by the plain (click) formatter, not rich:
    it keeps [brackets] and units, shows a flag as `--json` (not `--json <bool>`), and
    `calib --help` does not import rich (benchmarks/bench_help.py)."""
    return typer.Typer(help=help_text, cls=_Group, no_args_is_help=True, add_completion=False, add_help_option=False,
                       callback=_group, pretty_exceptions_enable=False, rich_markup_mode=None)


app = _typer("Calibrate and validate the strain-gauge sensors of torque-controlled robots: FT sensors, "
             "joint torque sensors, thermal compensation (any URDF robot; iCub files and models built in).")
simulate_app = _typer("Write synthetic datasets with known ground truth.")
firmware_app = _typer("Read and compare iCub strain-board calibration files and ATI DAQ .cal files.")
app.add_typer(simulate_app, name="simulate")
app.add_typer(firmware_app, name="firmware")


# Options of several commands, each defined once; a command gives its own default.
_Out = Annotated[Path, typer.Option("--out", help="Output folder.")]
_NoReport = Annotated[bool, typer.Option("--no-report", help="Skip the PNG figures and report.html.")]
_Model = Annotated[Optional[str], typer.Option("--model", help="icub-models robot name (default iCubGenova04).")]
_Urdf = Annotated[Optional[Path], typer.Option("--urdf", help="Any URDF file instead of --model.")]
_Side = Annotated[str, typer.Option("--side", help="right or left arm.")]
_WrenchTopic = Annotated[Optional[str], typer.Option(
    "--wrench-topic", help="Bag: the geometry_msgs/msg/WrenchStamped topic (default: the only one).")]
_JointTopic = Annotated[Optional[str], typer.Option(
    "--joint-topic", help="Bag: the sensor_msgs/msg/JointState topic (default: the only one).")]
_Force = Annotated[bool, typer.Option(
    "--force", help="Write into a non-empty --out (same-name files replaced, others kept).")]
_Seed = Annotated[int, typer.Option("--seed", help="Random seed.")]
_Json = Annotated[bool, typer.Option("--json", help="Print JSON instead of text.")]


_QUIET = False  # --quiet: nothing on stdout but what the user asked for (errors stay on stderr)


def _say(line: str) -> None:
    if _QUIET:
        return
    if ProgressBars.live is not None:  # above the live bars, which would otherwise erase it
        ProgressBars.live.say(escaped(line))
    else:
        typer.echo(escaped(line))


def _run(action: Callable[[], object]) -> None:
    """Call a procedure, print its lines, exit with its code.

    CalibError -> one line, exit 2; an interrupt -> exit 130 (the output folder is left as
    it was; main() says so); any other exception is a bug in calib -> one line naming a log
    file with the traceback, exit 3 (never 1, which means "a check failed").
    """
    import warnings

    try:
        # Warnings (numpy's RuntimeWarnings: overflow, invalid value) are held back: a
        # refusal is its one line alone; any other ending shows them afterwards.
        with warnings.catch_warnings(record=True) as held, working(_QUIET):
            outcome = action()
    except CalibError as error:
        typer.echo(f"calib: error: {escaped(error)}", err=True)
        raise typer.Exit(2) from None
    except KeyboardInterrupt:
        raise typer.Exit(130) from None  # the one line is printed by main()
    except Exception as error:  # a bug: keep the traceback for the report, show one line
        from calib._entry import interrupted

        if interrupted():  # the interrupt surfaced as another error inside a C extension
            raise typer.Exit(130) from None
        import tempfile
        import traceback

        log = Path(tempfile.gettempdir()) / f"calib-error-{os.getpid()}.log"
        try:
            log.write_text(traceback.format_exc(), encoding="utf-8")
            where = f"; the traceback is in {log}"
        except OSError:
            where = ""
        typer.echo(f"calib: internal error ({type(error).__name__}: {escaped(str(error))[:200]}){where}; "
                   "please report it", err=True)
        raise typer.Exit(3) from None
    for warning in held:
        warnings.showwarning(warning.message, warning.category, warning.filename, warning.lineno)
    for line in getattr(outcome, "lines", ()):
        _say(line)
    raise typer.Exit(getattr(outcome, "exit_code", 0))


@app.callback(invoke_without_command=True)
def _root(
    ctx: typer.Context,
    version: bool = typer.Option(False, "--version", help="Print the version and exit."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Print nothing but errors (exit codes unchanged)."),
    show_help: bool = _help_option(),
) -> None:
    global _QUIET
    _QUIET = quiet
    if version:
        from calib import __version__

        typer.echo(f"calib {__version__}")
        raise typer.Exit(0)
    if ctx.invoked_subcommand is None:  # `calib -q` alone: as `calib` alone (_Group.parse_args)
        typer.echo(ctx.get_help())
        raise typer.Exit(2)


@app.command(cls=_Command)
def demo(out: Path = typer.Option(Path("reports"), "--out", help="Folder for the reports and index.html.")) -> None:
    """Run truss-loads, ft-matrix, fit-temperature, check-joints, ft-insitu and payload on the shipped datasets; write OUT/index.html."""
    from calib.procedures.demo import run_demo

    _run(lambda: run_demo(out, on_line=_say))


@app.command("ft-matrix", cls=_Command)
def ft_matrix(
    loads: Optional[Path] = typer.Option(None, "--loads", help="Loads CSV/Parquet: case, fx, fy, fz, tx, ty, tz (N, N m), optional weight."),
    raw: Optional[Path] = typer.Option(None, "--raw", help="Raw CSV/Parquet: case, ch0..ch5 (signed ADC counts) (optional: group), one row per sample; case 'tare' = unloaded."),
    truss: Optional[Path] = typer.Option(None, "--truss", help="Truss YAML giving the loads (instead of --loads) and the archive layout (default with --workbench: the shipped iCub V3 cross)."),
    workbench: Optional[Path] = typer.Option(None, "--workbench", help="Workbench acquisition folder: output1.dat, output3.dat .. output88.dat, each starting with its own tare."),
    block_samples: int = typer.Option(1000, "--block-samples", help="Samples per block in the workbench files."),
    offset: Optional[str] = typer.Option(None, "--offset", help="tare | fit | none (default: tare when tare rows exist, else fit)."),
    serial: Optional[str] = typer.Option(None, "--serial", help="Sensor serial, used in the firmware file names (default: the register file's)."),
    prior: Optional[Path] = typer.Option(None, "--prior", help="The sensor's current firmware file (.txt or .dat) to compare with; a .dat also gives the registers of the new .dat."),
    amplifier_registers: Optional[Path] = typer.Option(None, "--amplifier-registers", help="The sensor's calibrationData<SN>.dat whose amplifier registers (or DAC offsets) and tare the new .dat keeps."),
    out: _Out = Path("reports/ft-matrix"),
    allow_saturated: bool = typer.Option(False, "--allow-saturated", help="Use saturated samples (ADC rails; outside 1000..64000 for the workbench archive)."),
    max_residual_pct: float = typer.Option(1.0, "--max-residual-pct", help="Pass limit: residual RMS per component, % of its applied range."),
    max_loo_pct: float = typer.Option(2.0, "--max-loo-pct", help="Pass limit: leave-one-out RMS per component, % of its range."),
    max_quantization_pct: float = typer.Option(0.1, "--max-quantization-pct", help="Pass limit: extra RMS error of the Q1.15 firmware matrix, % of range (or the residual RMS if larger)."),
    min_effective_bits: float = typer.Option(12.0, "--min-effective-bits", help="Pass limit: effective ADC resolution per channel (bits)."),
    write_firmware_on_fail: bool = typer.Option(False, "--write-firmware-on-fail", help="Write the firmware files even when a check fails."),
    no_report: bool = typer.Option(False, "--no-report", help="Skip the PNG figures and report.html (batch use)."),
) -> None:
    """Compute the 6x6 FT calibration matrix from truss load cases and write the iCub firmware files."""
    from calib.ft import FTLimits
    from calib.procedures.ft_matrix import FtMatrixRequest, run_ft_matrix

    limits = FTLimits(max_residual_pct=max_residual_pct, max_loo_pct=max_loo_pct, min_effective_bits=min_effective_bits,
                      max_quantization_pct=max_quantization_pct)
    request = FtMatrixRequest(loads, raw, truss_path=truss, workbench_dir=workbench, block_samples=block_samples,
                              offset=offset, serial=serial, prior_path=prior, registers_path=amplifier_registers,
                              allow_saturated=allow_saturated, limits=limits,
                              write_firmware_on_fail=write_firmware_on_fail)
    _run(lambda: run_ft_matrix(request, out_dir=out, write_report=not no_report))


@app.command("fit-temperature", cls=_Command)
def fit_temperature(
    sweep: Path = typer.Argument(..., metavar="SWEEP", help="Sweep CSV/Parquet: sensor, channel, gauge, temperature_c, resistance_ohm (optional: leg, time_s)."),
    out: _Out = Path("reports/fit-temperature"),
    t0: float = typer.Option(20.0, "--t0", help="Reference temperature T0 of the gauge model (C)."),
    max_linearity_c: float = typer.Option(0.1, "--max-linearity-c", help="Pass limit: largest linear-fit residual (C)."),
    max_hysteresis_c: float = typer.Option(0.1, "--max-hysteresis-c", help="Pass limit: largest up/down difference (C)."),
    max_residual_drift_uv_per_v: float = typer.Option(500.0, "--max-residual-drift-uv-per-v", help="Pass limit: peak-to-peak bridge output over the sweep with the parts to build (uV/V)."),
    topology: str = typer.Option("shunt-series", "--topology", help="shunt-series (Rp across the gauge, Rs in series) or series-shunt."),
    objective: str = typer.Option("match", "--objective", help="match (equal arms at every temperature) or drift (equal slopes only)."),
    series: str = typer.Option("E96", "--series", help="Standard resistor series: E24, E48, E96, E192 or none."),
    tolerance_pct: float = typer.Option(1.0, "--tolerance-pct", help="Resistor tolerance for the Monte-Carlo (%)."),
    draws: int = typer.Option(2000, "--draws", help="Monte-Carlo draws."),
    seed: int = typer.Option(0, "--seed", help="Monte-Carlo seed."),
    excitation_v: float = typer.Option(5.0, "--excitation-v", help="Bridge excitation (V)."),
    amp_gain: Optional[float] = typer.Option(None, "--amp-gain", help="Amplifier gain, to express drift in ADC counts."),
    adc_bits: int = typer.Option(16, "--adc-bits", help="ADC resolution (bits)."),
    adc_range_v: float = typer.Option(5.0, "--adc-range-v", help="ADC input range (V)."),
    sensitivity: list[str] = typer.Option([], "--sensitivity-uv-per-v-per-unit",
                                          help="SENSOR=VALUE or SENSOR/CHANNEL=VALUE: bridge sensitivity, for the apparent load drift. Repeatable."),
    no_report: _NoReport = False,
) -> None:
    """Check each gauge's linearity and hysteresis and fit the series/parallel compensation resistors."""
    from calib.procedures.fit_temperature import FitTemperatureRequest, run_fit_temperature
    from calib.thermal import CompensationSpec

    spec = CompensationSpec(topology=topology, objective=objective, series=series, tolerance_pct=tolerance_pct,
                            monte_carlo_draws=draws, seed=seed, excitation_v=excitation_v, amp_gain=amp_gain,
                            adc_bits=adc_bits, adc_range_v=adc_range_v)
    request = FitTemperatureRequest(sweep, t0_c=t0, max_linearity_c=max_linearity_c, max_hysteresis_c=max_hysteresis_c,
                                    max_residual_drift_uv_per_v=max_residual_drift_uv_per_v, spec=spec,
                                    sensitivities=tuple(sensitivity))
    _run(lambda: run_fit_temperature(request, out_dir=out, write_report=not no_report))


@app.command("check-joints", cls=_Command)
def check_joints(
    sweeps: Optional[Path] = typer.Argument(None, metavar="SWEEPS", help="Sweeps CSV/Parquet: joint, q_<joint> (deg; m for a prismatic joint) with the URDF's joint names (an iCub: q_shoulder_pitch .. q_elbow), tau_measured_nm (optional: direction)."),
    dumper: Optional[Path] = typer.Option(None, "--dumper", help="yarpdatadumper folder instead of SWEEPS: static postures of <side>_arm/stateExt:o, its torque group as the measurement."),
    ports: Optional[Path] = typer.Option(None, "--ports", help="YAML port map for other robots and setups."),
    static_speed_deg_s: float = typer.Option(0.5, "--static-speed-deg-s", help="Dumper, bag: a posture is static while every joint is slower than this (deg/s)."),
    static_min_s: float = typer.Option(1.0, "--static-min-s", help="Dumper, bag: shortest static segment (s)."),
    model: _Model = None,
    urdf: _Urdf = None,
    side: _Side = "right",
    gravity: Optional[str] = typer.Option(None, "--gravity", help="gx,gy,gz in the root frame (m/s^2) (default 0,0,-9.81)."),
    tolerance_nm: float = typer.Option(0.3, "--tolerance-nm", help="Pass limit: RMS error per joint (N m)."),
    max_gain_error: float = typer.Option(5.0, "--max-gain-error", help="Pass limit: |gain - 1| of measured against model torque per joint (%)."),
    allow_out_of_range: bool = typer.Option(False, "--allow-out-of-range", help="Use postures outside the URDF joint limits."),
    joints: Optional[str] = typer.Option(None, "--joints", help="Joints to check, e.g. shoulder_lift_joint,elbow_joint (default: every joint named in the sweeps)."),
    bag: Optional[Path] = typer.Option(None, "--bag", help="ROS 2 bag folder instead of SWEEPS: static postures of its JointState (joints by URDF name), effort as the measured torque."),
    joint_topic: _JointTopic = None,
    out: _Out = Path("reports/check-joints"),
    no_report: _NoReport = False,
) -> None:
    """Check the joint torque sensors against the gravity torques of the robot model."""
    from calib.procedures.check_joints import CheckJointsRequest, run_check_joints
    from calib.procedures.robot_options import RobotOptions

    request = CheckJointsRequest(sweeps, dumper=dumper, ports_path=ports, bag=bag, joint_topic=joint_topic,
                                 robot=RobotOptions(model=model, urdf=urdf, side=side, gravity=gravity),
                                 static_speed_deg_s=static_speed_deg_s, static_min_s=static_min_s,
                                 tolerance_nm=tolerance_nm, max_gain_error_pct=max_gain_error,
                                 allow_out_of_range=allow_out_of_range, joints=joints)
    _run(lambda: run_check_joints(request, out_dir=out, write_report=not no_report))


@app.command("gravity", cls=_Command)
def gravity_command(
    q: Optional[str] = typer.Option(None, "--q", help="Posture by the URDF's joint names, e.g. shoulder_lift_joint=-90,elbow_joint=45 (deg; m for a prismatic joint; an iCub's arm: shoulder_pitch=-30,elbow=45); others 0, or the middle of their limits when 0 is outside them."),
    postures: Optional[Path] = typer.Option(None, "--postures", help="CSV/Parquet of postures: q_<joint> columns (deg; m for a prismatic joint)."),
    out: Optional[Path] = typer.Option(None, "--out", help="With --postures: CSV to write (adds tau_<joint> columns, N m)."),
    model: _Model = None,
    urdf: _Urdf = None,
    side: _Side = "right",
    gravity: Optional[str] = typer.Option(None, "--gravity", help="gx,gy,gz in the root frame (m/s^2)."),
    json_output: bool = typer.Option(False, "--json", help="Print JSON (with --q)."),
    allow_out_of_range: bool = typer.Option(False, "--allow-out-of-range", help="Accept postures outside the URDF joint limits."),
) -> None:
    """Gravity torque of every actuated joint (N m; an iCub: the --side arm's) for a posture or a file of postures."""
    from calib.procedures.check_joints import GravityRequest, run_gravity
    from calib.procedures.robot_options import RobotOptions

    robot = RobotOptions(model=model, urdf=urdf, side=side, gravity=gravity)
    _run(lambda: run_gravity(GravityRequest(q=q, postures=postures, out=out, robot=robot, as_json=json_output,
                                            allow_out_of_range=allow_out_of_range)))


@app.command("shoulder-coupling", cls=_Command)
def shoulder_coupling(
    r: Optional[float] = typer.Option(None, "--r", help="Pulley ratio (default 40/65)."),
    json_output: bool = typer.Option(False, "--json", help="Print JSON."),
) -> None:
    """Print the shoulder cable-differential matrices T, T^T, T^-T and the encoder mapping."""
    from calib.procedures.check_joints import run_shoulder_coupling

    _run(lambda: run_shoulder_coupling(r, as_json=json_output))


@app.command("ft-insitu", cls=_Command)
def ft_insitu(
    log: Optional[Path] = typer.Argument(None, metavar="LOG", help="Log CSV/Parquet: q_<joint> (deg), ch0..ch5 (counts) or fx..tz (N, N m) (optional: temperature_c, payload, time_s)."),
    dumper: Optional[Path] = typer.Option(None, "--dumper", help="yarpdatadumper folder: <DIR>/icub/<part>/<port>/data.log (instead of LOG)."),
    bag: Optional[Path] = typer.Option(None, "--bag", help="ROS 2 bag folder (sqlite3 or mcap): WrenchStamped readings and JointState positions by name (instead of LOG)."),
    wrench_topic: _WrenchTopic = None,
    joint_topic: _JointTopic = None,
    ports: Optional[Path] = typer.Option(None, "--ports", help="YAML port map (prefix, state_port, parts, sensors) for other robots and setups."),
    sensor: Optional[str] = typer.Option(None, "--sensor", help="URDF FT sensor, e.g. r_arm_ft, l_leg_ft, r_foot_ft (default: the --side arm's)."),
    sensor_frame: Optional[str] = typer.Option(None, "--sensor-frame", help="Any URDF: the link or joint where the sensor is (e.g. tool0, wrist_3_link); it measures what the side beyond weighs, in that frame."),
    fixed_frame: str = typer.Option("root_link", "--fixed-frame", help="Frame held by the world: root_link (on a pole) or l_sole / r_sole (standing); any URDF: its root link."),
    prior: Optional[Path] = typer.Option(None, "--prior", help="Counts: the sensor's firmware matrix (.txt or .dat). Wrenches: wholeBodyDynamics XML (default: identity)."),
    model: Optional[str] = typer.Option(None, "--model", help="icub-models robot name (default iCubGenova04 for a LOG file; a --dumper or --bag log needs --model or --urdf)."),
    urdf: _Urdf = None,
    side: str = typer.Option("right", "--side", help="right or left: the default arm sensor and the short q_ column names."),
    gravity: Optional[str] = typer.Option(None, "--gravity", help="gx,gy,gz in the fixed frame (m/s^2; default 0,0,-9.81)."),
    payloads: Optional[Path] = typer.Option(None, "--payloads", help="YAML: label -> {mass_kg, frame, com_m}."),
    temperature: bool = typer.Option(False, "--temperature", help="Fit a temperature coefficient per axis (needs temperature_c)."),
    lam: Optional[float] = typer.Option(None, "--lambda", help="Regularisation towards the prior, every axis (counts^2 or N^2; default: chosen per axis by cross-validation)."),
    lambda_sweep: bool = typer.Option(False, "--lambda-sweep", help="Choose lambda by cross-validation and plot the curve (the default without --lambda)."),
    folds: Optional[int] = typer.Option(None, "--folds", help="Cross-validation folds (by time and by posture); default 5, fewer on a log too short for blocks of 5 s; 0 judges in-sample (needs --lambda).", show_default=False),
    evaluate_only: bool = typer.Option(False, "--evaluate-only", help="Fit only the offset: how well does the prior explain the log?"),
    tolerance_n: Optional[float] = typer.Option(None, "--tolerance-n", help="Optional absolute limit: RMS force error per axis (N); no default, none fits every sensor kind."),
    tolerance_nm: Optional[float] = typer.Option(None, "--tolerance-nm", help="Optional absolute limit: RMS torque error per axis (N m)."),
    t0: float = typer.Option(20.0, "--t0", help="Reference temperature of the temperature terms (C)."),
    max_gap_s: float = typer.Option(0.1, "--max-gap-s", help="Dumper, bag: a longer gap in a stream drops the FT samples inside it (s)."),
    window: Optional[str] = typer.Option(None, "--window", help="Dumper, bag: START:END seconds from the earliest first sample."),
    exclude: Optional[list[str]] = typer.Option(None, "--exclude", help="START:END seconds to leave out of the fit (repeatable; times as --window counts them)."),
    validate_window: Optional[str] = typer.Option(None, "--validate-window", help="START:END seconds left out of the fit and used to judge it."),
    validate_dumper: Optional[Path] = typer.Option(None, "--validate-dumper", help="Another yarpdatadumper log of the same sensor to judge the fit on."),
    validate_log: Optional[Path] = typer.Option(None, "--validate-log", help="Another CSV/Parquet log of the same sensor to judge the fit on."),
    allow_saturated: bool = typer.Option(False, "--allow-saturated", help="Use samples at the ADC rails."),
    allow_out_of_range: bool = typer.Option(False, "--allow-out-of-range", help="Keep samples with joints more than 2 deg past their URDF limits in the fit even where the residual shows the model failing there (default: those left out; all reported)."),
    keep_suspect: bool = typer.Option(False, "--keep-suspect", help="Keep the stretches where the residual shifts (contacts, cables) in the fit."),
    noise_correction: bool = typer.Option(True, "--noise-correction/--no-noise-correction",
                                          help="Correct the fit for the noise of the readings (errors in variables)."),
    serial: Optional[str] = typer.Option(None, "--serial", help="Sensor serial, used in the firmware file names."),
    amplifier_registers: Optional[Path] = typer.Option(None, "--amplifier-registers", help="The sensor's calibrationData<SN>.dat whose registers and tare the new .dat keeps (when --prior is a .txt)."),
    write_firmware_on_fail: bool = typer.Option(False, "--write-firmware-on-fail", help="Write the calibration files even when a check fails."),
    out: _Out = Path("reports/ft-insitu"),
    no_report: _NoReport = False,
) -> None:
    """Calibrate or validate a mounted FT sensor from the robot's own weight (model-based)."""
    from calib.procedures.ft_insitu import InsituOptions, InsituRequest, run_ft_insitu
    from calib.procedures.robot_options import RobotOptions, parse_window

    def action():
        options = InsituOptions(temperature=temperature, lam=lam, lambda_sweep=lambda_sweep, folds=folds,
                                evaluate_only=evaluate_only, tolerance_n=tolerance_n, tolerance_nm=tolerance_nm,
                                t0_c=t0, allow_saturated=allow_saturated, allow_out_of_range=allow_out_of_range,
                                keep_suspect=keep_suspect, noise_correction=noise_correction,
                                exclude=tuple(parse_window(w, "--exclude") for w in exclude or ()),
                                validate_window=parse_window(validate_window, "--validate-window"),
                                max_gap_s=max_gap_s, window=parse_window(window))
        request = InsituRequest(log_path=log, prior_path=prior, dumper=dumper, bag=bag, ports_path=ports,
                                wrench_topic=wrench_topic, joint_topic=joint_topic,
                                robot=RobotOptions(model=model, urdf=urdf, side=side, gravity=gravity, sensor=sensor,
                                                   sensor_frame=sensor_frame, fixed_frame=fixed_frame),
                                payloads_path=payloads, serial=serial,
                                registers_path=amplifier_registers, validate_dumper=validate_dumper,
                                validate_log=validate_log, write_firmware_on_fail=write_firmware_on_fail,
                                options=options)
        return run_ft_insitu(request, out_dir=out, write_report=not no_report)

    _run(action)


@app.command("payload", cls=_Command)
def payload(
    log: Optional[Path] = typer.Argument(None, metavar="LOG", help="Log CSV/Parquet: fx..tz (N, N m) and q_<joint> (deg; m for prismatic joints; needs --urdf, --sensor-frame), or the sensor's orientation qx,qy,qz,qw in the world, or gravity gx,gy,gz in the sensor frame (m/s^2); time_s (s) (without it each row is one static pose). Or kth force_torque_tools' ft_calib_meas.txt (found by its '%' header; no URDF needed)."),
    bag: Optional[List[Path]] = typer.Option(None, "--bag", help="ROS 2 bag folder (sqlite3 or mcap) with WrenchStamped and JointState topics (instead of LOG); repeat it for bags of a sensor zeroed anew: each bag a session with its own bias."),
    wrench_topic: _WrenchTopic = None,
    joint_topic: _JointTopic = None,
    dumper: Optional[Path] = typer.Option(None, "--dumper", help="yarpdatadumper folder (iCub; with --sensor) instead of LOG."),
    ports: Optional[Path] = typer.Option(None, "--ports", help="Dumper: YAML port map for other robots and setups."),
    model: Optional[str] = typer.Option(None, "--model", help="icub-models robot name (a --dumper log needs it, or --urdf)."),
    urdf: Optional[Path] = typer.Option(None, "--urdf", help="Any URDF file: the robot the sensor is on."),
    sensor_frame: Optional[str] = typer.Option(None, "--sensor-frame", help="The link or joint where the sensor is (e.g. tool0): its axes are the sensor's; links beyond it in the URDF are subtracted."),
    sensor: Optional[str] = typer.Option(None, "--sensor", help="A URDF <sensor> tag instead of --sensor-frame (iCub: r_arm_ft, ...)."),
    fixed_frame: Optional[str] = typer.Option(None, "--fixed-frame", help="Frame held by the world (default: the URDF's root link)."),
    gravity: Optional[str] = typer.Option(None, "--gravity", help="gx,gy,gz in the fixed (or world) frame, m/s^2 (default 0,0,-9.81)."),
    static_speed_deg_s: float = typer.Option(0.5, "--static-speed-deg-s", help="A pose is static while every joint (or the sensor's orientation) is slower than this (deg/s; mm/s for prismatic joints)."),
    static_min_s: float = typer.Option(1.0, "--static-min-s", help="Shortest static stretch used (s, after settling)."),
    settle_s: float = typer.Option(0.25, "--settle-s", help="Dropped at the start of each static stretch (s): the vibration after a stop."),
    max_gap_s: float = typer.Option(0.1, "--max-gap-s", help="A longer gap in the joint stream ends a static stretch (s)."),
    flip_sign: bool = typer.Option(False, "--flip-sign", help="The driver publishes the wrench the sensor applies to the tool: negate every reading."),
    fit_rotation: bool = typer.Option(False, "--fit-rotation", help="Also fit the sensor's mounting rotation relative to the frame (small angles)."),
    kth_before_2021: bool = typer.Option(False, "--kth-before-2021", help="LOG is a kth ft_calib_meas.txt recorded before kth's PR #18 (2021): its gx,gy,gz is the accelerometer's reading (pointing up), not the gravity."),
    tolerance_n: float = typer.Option(2.0, "--tolerance-n", help="Pass limit: force residual RMS per axis over the poses (N)."),
    tolerance_nm: float = typer.Option(0.2, "--tolerance-nm", help="Pass limit: torque residual RMS per axis over the poses (N m)."),
    expect_mass: Optional[float] = typer.Option(None, "--expect-mass", help="Known-weight check: the known mass (kg) of what the fit identifies (the tool beyond the URDF's links); fails (exit 1) beyond 3 standard errors + --mass-tol-kg."),
    expect_com: Optional[str] = typer.Option(None, "--expect-com", help="Known-weight check: the known centre of mass x,y,z (m, sensor frame); fails per axis beyond 3 standard errors + --com-tol-m."),
    mass_tol_kg: float = typer.Option(0.05, "--mass-tol-kg", help="Known-weight check: tolerance added to 3 standard errors (kg; local gravity, sensor gain error)."),
    com_tol_m: float = typer.Option(0.005, "--com-tol-m", help="Known-weight check: tolerance added to 3 standard errors per axis (m)."),
    allow_out_of_range: bool = typer.Option(False, "--allow-out-of-range", help="Use joint angles that look like radians or lie far (30 deg) past the URDF limits in most poses, instead of refusing the log."),
    write_firmware_on_fail: bool = typer.Option(False, "--write-firmware-on-fail", help="Write the ft_tools and force_torque_tools files even when a check fails (their first line names the failed checks)."),
    plan: Optional[int] = typer.Option(None, "--plan", help="Choose N poses from --candidates by D-optimal design instead of fitting (candidates outside the URDF joint limits are dropped)."),
    candidates: Optional[Path] = typer.Option(None, "--candidates", help="With --plan: CSV/Parquet of candidate postures (q_<joint> deg, m for a prismatic joint; or qx..qw, or gx..gz)."),
    noise_n: float = typer.Option(0.1, "--noise-n", help="With --plan: force noise of one averaged pose (N), for the predicted errors."),
    noise_nm: float = typer.Option(0.005, "--noise-nm", help="With --plan: torque noise of one averaged pose (N m)."),
    out: _Out = Path("reports/payload"),
    no_report: bool = typer.Option(False, "--no-report", help="Skip report.html."),
) -> None:
    """Identify a tool's mass, centre of mass and the FT sensor's bias from static poses; write the ft_tools and force_torque_tools files."""
    from calib.errors import OptionError
    from calib.procedures.payload import PayloadOptions, PayloadRequest, run_payload
    from calib.procedures.payload_checks import parse_com
    from calib.procedures.payload_plan import PlanRequest, run_payload_plan
    from calib.procedures.robot_options import RobotOptions

    robot = RobotOptions(model=model, urdf=urdf, gravity=gravity, sensor=sensor, sensor_frame=sensor_frame,
                         fixed_frame=fixed_frame)

    def action():
        if plan is not None or candidates is not None:
            if plan is None or candidates is None:
                raise OptionError("--plan N and --candidates FILE go together")
            if log is not None or bag or dumper is not None:
                raise OptionError("--plan chooses poses to record: it takes --candidates, not a log")
            return run_payload_plan(PlanRequest(candidates, plan, robot=robot, noise_n=noise_n, noise_nm=noise_nm),
                                    out_dir=out)
        options = PayloadOptions(static_speed_deg_s=static_speed_deg_s, static_min_s=static_min_s, settle_s=settle_s,
                                 max_gap_s=max_gap_s, flip_sign=flip_sign, fit_rotation=fit_rotation,
                                 kth_before_2021=kth_before_2021, tolerance_n=tolerance_n, tolerance_nm=tolerance_nm,
                                 expect_mass_kg=expect_mass, expect_com_m=parse_com(expect_com),
                                 mass_tol_kg=mass_tol_kg, com_tol_m=com_tol_m, allow_out_of_range=allow_out_of_range,
                                 write_files_on_fail=write_firmware_on_fail)
        request = PayloadRequest(log, bags=tuple(bag or ()), wrench_topic=wrench_topic, joint_topic=joint_topic,
                                 dumper=dumper, ports_path=ports, robot=robot, options=options)
        return run_payload(request, out_dir=out, write_report=not no_report)

    _run(action)


@app.command("truss-loads", cls=_Command)
def truss_loads(
    truss: Path = typer.Argument(..., metavar="TRUSS", help="Truss YAML: cases with name, mass_kg, direction, point_m (optional: weight)."),
    out: Optional[Path] = typer.Option(None, "--out", help="Loads CSV to write (default: print to stdout)."),
) -> None:
    """Compute the load of every truss case (F = m g u, T = p x F) as a loads CSV."""
    from calib.procedures.ft_matrix import run_truss_loads

    _run(lambda: run_truss_loads(truss, out))


@simulate_app.command("ft", cls=_Command)
def simulate_ft(
    out: Path = typer.Option(..., "--out", help="Output folder for loads.csv, raw.csv, truth.json."),
    force: _Force = False,
    seed: _Seed = 0,
    samples_per_case: int = typer.Option(1000, "--samples-per-case", help="ADC samples per case (and in the tare block)."),
    noise_lsb: float = typer.Option(4.0, "--noise-lsb", help="Gaussian noise RMS in ADC counts."),
    truss: Optional[Path] = typer.Option(None, "--truss", help="Truss YAML (default: the shipped iCub V3 cross)."),
    workbench: bool = typer.Option(False, "--workbench", help="Write the workbench acquisition archive (output*.dat, a tare per file) instead of raw.csv."),
) -> None:
    """Synthetic truss calibration from a known three-spoke sensor matrix and offset."""
    from calib.procedures.ft_matrix import run_simulate_ft

    _run(lambda: run_simulate_ft(out, force=force, seed=seed, samples_per_case=samples_per_case, noise_lsb=noise_lsb, truss_path=truss,
                                 workbench=workbench))


@simulate_app.command("thermal", cls=_Command)
def simulate_thermal(
    out: Path = typer.Option(..., "--out", help="Output folder for sweep.csv and truth.json."),
    force: _Force = False,
    seed: _Seed = 0,
    time_series: bool = typer.Option(False, "--time-series", help="Write samples every minute (time_s) showing the settling."),
) -> None:
    """Synthetic climate-chamber sweep of the arm's torque sensors and FT channels, with truth."""
    from calib.procedures.fit_temperature import run_simulate_thermal

    _run(lambda: run_simulate_thermal(out, force=force, seed=seed, time_series=time_series))


@simulate_app.command("joints", cls=_Command)
def simulate_joints(
    out: Path = typer.Option(..., "--out", help="Output folder for sweeps.csv and truth.json."),
    force: _Force = False,
    seed: _Seed = 0,
    model: _Model = None,
    side: _Side = "right",
) -> None:
    """Synthetic static joint sweeps from the arm model, with gain, offset, stiction, noise and a payload."""
    from calib.procedures.check_joints import run_simulate_joints

    _run(lambda: run_simulate_joints(out, force=force, seed=seed, model=model, side=side))


@simulate_app.command("insitu", cls=_Command)
def simulate_insitu(
    out: Path = typer.Option(..., "--out", help="Output folder for log.csv, payloads.yaml, matrix_PRIOR.txt, truth.json (or a dumper folder)."),
    force: _Force = False,
    seed: _Seed = 0,
    rows: int = typer.Option(20000, "--rows", help="Rows of the log (split over the payload recordings)."),
    model: _Model = None,
    side: _Side = "right",
    dumper: bool = typer.Option(False, "--dumper", help="Write a yarpdatadumper folder of a robot standing on a foot instead (wrench readings)."),
    sensor: str = typer.Option("r_leg_ft", "--sensor", help="With --dumper: the FT sensor."),
    fixed_frame: str = typer.Option("l_sole", "--fixed-frame", help="With --dumper: the frame held by the world."),
    seconds: float = typer.Option(120.0, "--seconds", help="With --dumper: length of the log (s)."),
) -> None:
    """Synthetic in-situ log with known truth: the arm with payloads and temperature drift, or a dumper log."""
    from calib.procedures.ft_insitu import InsituSimulation, run_simulate_insitu

    request = InsituSimulation(seed=seed, rows=rows, model=model, side=side, dumper=dumper, sensor=sensor,
                               fixed_frame=fixed_frame, seconds=seconds)
    _run(lambda: run_simulate_insitu(request, out_dir=out, force=force))


@simulate_app.command("payload", cls=_Command)
def simulate_payload(
    out: Path = typer.Option(..., "--out", help="Output folder for bag/ (or log.csv) and truth.json."),
    urdf: Path = typer.Option(..., "--urdf", help="The robot's URDF, e.g. the UR5 of example-robot-data."),
    sensor_frame: str = typer.Option(..., "--sensor-frame", help="The link or joint where the sensor is, e.g. tool0."),
    storage: str = typer.Option("mcap", "--storage", help="mcap or sqlite3 (a ROS 2 bag), or csv (a log table)."),
    poses: int = typer.Option(12, "--poses", help="Static poses visited (held 3 s, 2 s moves between)."),
    force: _Force = False,
    seed: _Seed = 0,
    noise: Optional[str] = typer.Option(None, "--noise", help="FORCE_N,TORQUE_NM: white noise per sample (default 0.25,0.01, an ATI Axia80's)."),
    pose_error: Optional[str] = typer.Option(None, "--pose-error", help="FORCE_N,TORQUE_NM: error per held pose that averaging keeps (default 0.15,0.002, an ATI Axia80's)."),
) -> None:
    """Synthetic ROS 2 bag (or log) of a robot with a known tool on a wrist FT sensor, with truth."""
    from calib.procedures.simulate_payload import SimulatePayloadRequest, run_simulate_payload

    request = SimulatePayloadRequest(urdf, sensor_frame, storage=storage, poses=poses, seed=seed, noise=noise,
                                     pose_error=pose_error)
    _run(lambda: run_simulate_payload(request, out_dir=out, force=force))


@firmware_app.command("show", cls=_Command)
def firmware_show(
    file: Path = typer.Argument(..., metavar="FILE", help="matrix_<SERIAL>.txt, calibrationData<SERIAL>.dat or an ATI .cal file"),
    json_output: _Json = False,
    max_quantization_pct: float = typer.Option(0.1, "--max-quantization-pct", help="Pass limit: each row's quantisation error, % of its range (as ft-matrix's check)."),
) -> None:
    """Print the physical matrix, full scales, each row's overflow verdict, quantisation error and read-back integrity (exit 1 if a row can overflow, is too coarse or looks corrupted); for a .cal, its user matrix in N and N m per volt (exit 1 if its Axis and UserAxis rows disagree)."""
    from calib.procedures.firmware import show_firmware

    _run(lambda: show_firmware(file, as_json=json_output, max_quantization_pct=max_quantization_pct))


@firmware_app.command("compare", cls=_Command)
def firmware_compare(
    a: Path = typer.Argument(..., metavar="A", help="First firmware file (.txt or .dat), e.g. the file you flashed, or an ATI .cal file."),
    b: Path = typer.Argument(..., metavar="B", help="Second firmware file, e.g. what was read back from the board (a .cal with a .cal)."),
    json_output: _Json = False,
) -> None:
    """Compare two firmware files, or two ATI .cal files, entry by entry (exit 0 equal, 1 different)."""
    from calib.procedures.firmware import compare_firmware_files

    _run(lambda: compare_firmware_files(a, b, as_json=json_output))


def main() -> None:
    """Run the app: usage errors are one line (exit 2). The console script is
    calib._entry:main, which also turns SIGINT/SIGTERM at any moment into exit 130."""
    import calib.procedures

    calib.procedures.COMMAND_LINE = ("calib", *sys.argv[1:])
    try:
        code = app(prog_name="calib", standalone_mode=False)
    except KeyboardInterrupt:
        code = 130
    except Exception as error:
        # typer's (vendored) click raises UsageError and friends: one line, not a box
        if not (hasattr(error, "format_message") and hasattr(error, "exit_code")):
            raise
        context = getattr(error, "ctx", None)
        path = getattr(context, "command_path", None) or "calib"
        typer.echo(f"calib: error: {escaped(error.format_message())} (see '{path} --help')", err=True)
        sys.exit(2 if error.exit_code not in (0, 1) else error.exit_code)
    if code == 130:  # an interrupt, wherever it struck (typer turns one into exit 130)
        raise KeyboardInterrupt
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    main()
