"""Raw FT samples and workbench archives from a known three-spoke sensor matrix and offset."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..ft import ADC_MAX, ADC_MIN

# Three-spoke FT sensor (iCub style): gauges ch1, ch2, ch5 sense in-plane bending of the
# spokes at 0, 120 and 240 degrees (fx, fy, tz); ch0, ch3, ch4 sense out-of-plane
# bending (fz, tx, ty). Gains chosen to match the magnitudes of real iCub matrices
# (about 0.02 N and 0.0002-0.0003 N m per count).
_IN_PLANE_CHANNELS = (1, 2, 5)
_OUT_OF_PLANE_CHANNELS = (0, 3, 4)
_SPOKE_ANGLES_RAD = np.deg2rad([0.0, 120.0, 240.0])


def three_spoke_matrix(
    in_plane_n_per_count: float = 0.0245,
    axial_n_per_count: float = 0.0190,
    bending_nm_per_count: float = 0.00031,
    twist_nm_per_count: float = 0.00021,
    gauge_height_m: float = 0.0085,
    coupling: float = 0.03,
    seed: int = 192,
) -> np.ndarray:
    """Calibration matrix C (N or N m per count) of an idealised three-spoke sensor.

    The structure follows the real iCub matrices: fy = k cos(theta_s) and fx = k sin(theta_s)
    on the in-plane channels, fz equal on the out-of-plane ones, tx = -k' sin, ty = -k' cos
    on those, tz equal on the in-plane ones, torques picking up the in-plane forces
    through the gauges' height above the frame origin; plus a seeded relative cross
    coupling of about `coupling` of each row's scale (machining and gauge placement).
    """
    matrix = np.zeros((6, 6))
    for s, ch in enumerate(_IN_PLANE_CHANNELS):
        matrix[0, ch] = in_plane_n_per_count * 2 / 3 * np.sin(_SPOKE_ANGLES_RAD[s]) * np.sqrt(3)
        matrix[1, ch] = in_plane_n_per_count * np.cos(_SPOKE_ANGLES_RAD[s])
        matrix[5, ch] = twist_nm_per_count
    for s, ch in enumerate(_OUT_OF_PLANE_CHANNELS):
        matrix[2, ch] = axial_n_per_count
        matrix[3, ch] = -bending_nm_per_count * 2 / 3 * np.sin(_SPOKE_ANGLES_RAD[s]) * np.sqrt(3)
        matrix[4, ch] = -bending_nm_per_count * np.cos(_SPOKE_ANGLES_RAD[s])
    # moments of the in-plane forces about the origin (signs as in the real iCub files)
    matrix[3] += gauge_height_m * matrix[1]
    matrix[4] -= gauge_height_m * matrix[0]
    rng = np.random.default_rng(seed)
    row_scale = np.abs(matrix).max(axis=1, keepdims=True)
    return matrix + coupling * row_scale * rng.standard_normal((6, 6)) / 3


DEFAULT_OFFSET_COUNTS = np.array([1210.0, -845.0, 330.0, -1520.0, 615.0, 905.0])


@dataclass(frozen=True)
class SyntheticFT:
    """Raw samples generated from a known matrix and offset."""

    cases: np.ndarray  # (samples,) case label per sample, 'tare' for the unloaded rows
    counts: np.ndarray  # (samples, 6) int64
    true_matrix: np.ndarray
    true_offset_counts: np.ndarray
    noise_lsb: float
    samples_per_case: int


def simulate_ft_samples(
    cases: tuple[str, ...],
    loads: np.ndarray,
    *,
    matrix: np.ndarray | None = None,
    offset_counts: np.ndarray | None = None,
    samples_per_case: int = 1000,
    noise_lsb: float = 4.0,
    seed: int = 0,
) -> SyntheticFT:
    """Samples = C^-1 f + offset + N(0, noise_lsb^2), rounded and clipped to 16 bits.

    A tare block (zero load) of the same length comes first, as in the iCub procedure.
    """
    matrix = three_spoke_matrix() if matrix is None else np.asarray(matrix, dtype=float)
    offset = DEFAULT_OFFSET_COUNTS if offset_counts is None else np.asarray(offset_counts, dtype=float)
    rng = np.random.default_rng(seed)
    wrench = np.vstack([np.zeros((1, 6)), np.asarray(loads, dtype=float)])
    labels = np.array(["tare", *cases], dtype=object)
    ideal = np.linalg.solve(matrix, wrench.T).T + offset  # (cases + 1, 6)
    samples = np.repeat(ideal, samples_per_case, axis=0)
    samples += noise_lsb * rng.standard_normal(samples.shape)
    counts = np.clip(np.rint(samples), ADC_MIN, ADC_MAX).astype(np.int64)
    return SyntheticFT(
        cases=np.repeat(labels, samples_per_case),
        counts=counts,
        true_matrix=matrix,
        true_offset_counts=offset,
        noise_lsb=noise_lsb,
        samples_per_case=samples_per_case,
    )


CROSS_MASS_KG = 1.8  # the calibration cross itself, loading the sensor in every mounting
CROSS_COM_M = (0.0, 0.0, 0.025)
WORKBENCH_STEP = 8  # strain2: 13-bit conversions shifted left by 3


@dataclass(frozen=True)
class SyntheticArchive:
    """A workbench acquisition archive: file name -> (samples x 7) integers, and its truth."""

    files: dict[str, np.ndarray]
    true_matrix: np.ndarray
    true_offset_counts: np.ndarray  # signed counts, without the cross
    tare_wrench: dict[str, np.ndarray]  # the cross's own wrench in each mounting (N, N m)


def simulate_workbench_archive(
    truss,
    *,
    matrix: np.ndarray | None = None,
    offset_counts: np.ndarray | None = None,
    block_samples: int = 1000,
    noise_lsb: float = 4.0,
    seed: int = 0,
    cross_mass_kg: float = CROSS_MASS_KG,
) -> SyntheticArchive:
    """The 13-file archive (docs/formats.md, workbench archive) for a truss with a file/block layout.

    In each file the sensor is mounted so that gravity pulls along the (mean) direction
    of that file's hung weights, so the cross's own weight (`cross_mass_kg` at
    CROSS_COM_M) adds a different wrench in every file: block 0 (the tare) reads
    C^-1 f_cross + offset, block k reads C^-1 (f_case + f_cross) + offset, plus noise,
    quantised to multiples of 8 counts, as unsigned offset-binary 0..65535. Column 1 is
    a sample counter.
    """
    from ..truss import hung_weight_wrench

    matrix = three_spoke_matrix() if matrix is None else np.asarray(matrix, dtype=float)
    offset = DEFAULT_OFFSET_COUNTS if offset_counts is None else np.asarray(offset_counts, dtype=float)
    rng = np.random.default_rng(seed)
    index = {case: k for k, case in enumerate(truss.cases)}
    files, tare_wrench = {}, {}
    counter = 0
    for name, cases in truss.files().items():
        rows = [index[c] for c in cases]
        direction = truss.wrench[rows, :3].sum(axis=0)
        direction = direction / np.linalg.norm(direction)
        cross = hung_weight_wrench(np.array([cross_mass_kg]), direction[None, :], np.array([CROSS_COM_M]),
                                   truss.g_m_per_s2)[0]
        wrench = np.vstack([cross, truss.wrench[rows] + cross])
        ideal = np.linalg.solve(matrix, wrench.T).T + offset
        samples = np.repeat(ideal, block_samples, axis=0) + noise_lsb * rng.standard_normal((len(wrench) * block_samples, 6))
        unsigned = np.clip(WORKBENCH_STEP * np.rint((samples + 32768) / WORKBENCH_STEP), 0, 65535 - 65535 % WORKBENCH_STEP)
        sample_counter = counter + np.arange(len(unsigned))
        counter += len(unsigned)
        files[name] = np.column_stack([sample_counter, unsigned]).astype(np.int64)
        tare_wrench[name] = cross
    return SyntheticArchive(files=files, true_matrix=matrix, true_offset_counts=offset, tare_wrench=tare_wrench)


def format_archive_file(values: np.ndarray) -> str:
    """One archive file's text: 7 space-separated integers per line."""
    return "\n".join(" ".join(str(int(v)) for v in row) for row in values) + "\n"
