"""The demo's reports as a browser sees them: every link and image resolves, nothing is
fetched from outside, and (with Debian's chromium) nothing scrolls sideways at 1280 px."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

REPORTS = ("ft-matrix", "fit-temperature", "check-joints", "ft-insitu", "payload")
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")



def _pages(demo: Path) -> list[Path]:
    return [demo / "index.html", *(demo / name / "report.html" for name in REPORTS)]


def test_every_link_and_image_resolves_and_nothing_is_external(demo):
    for page in _pages(demo):
        html = page.read_text()
        assert not re.search(r"""(src|href)=["']?(https?:)?//""", html), page  # no external URL
        for image in re.findall(r"""<img [^>]*src="([^"]+)\"""", html):
            assert image.startswith("data:image/png;base64,"), (page, image[:40])  # self-contained
        for link in re.findall(r"""<a [^>]*href="([^"]+)\"""", html):
            assert (page.parent / link).resolve().is_file(), (page, link)
    assert 'href="../index.html"' in (demo / "ft-matrix" / "report.html").read_text()


@pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed (.ci/run installs it when it can)")
def test_no_report_scrolls_sideways_in_a_1280_px_window(demo, tmp_path):
    """Every page in a 1280 x 900 px frame of one headless Chromium (one launch for all
    pages: the frames' documents are read once all have loaded): its scrollWidth, the
    width of its content, stays within the 1280 px."""
    import json

    pages = _pages(demo)
    frames = "".join(f'<iframe src="{page.as_uri()}" style="display:block;border:0;width:1280px;height:900px">'
                     "</iframe>" for page in pages)
    probe = tmp_path / "probe.html"
    probe.write_text("<!DOCTYPE html><html><head><title>not loaded</title></head><body style='margin:0'>" + frames
                     + "<script>window.addEventListener('load', () => { document.title = 'W=' + JSON.stringify("
                       "Array.from(document.querySelectorAll('iframe'), "
                       "f => f.contentDocument.documentElement.scrollWidth)); });</script></body></html>")
    done = subprocess.run(
        [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--allow-file-access-from-files", f"--user-data-dir={tmp_path / 'profile'}", "--window-size=1280,900",
         "--dump-dom", probe.as_uri()],
        capture_output=True, text=True, timeout=120)
    widths = re.search(r"<title>W=(\[[\d,]*\])</title>", done.stdout)
    assert widths, done.stderr[-500:]
    widths = json.loads(widths.group(1))
    assert len(widths) == len(pages)
    for page, width in zip(pages, widths):
        assert width <= 1280, (page, width)


def test_reports_readme_names_the_files_the_demo_writes(demo):
    """reports/README.md lists, per folder, files in backticks: each must be one the demo
    writes there (its ft-matrix firmware files are matrix_SIM.txt and calibrationDataSIM.dat)."""
    from helpers import REPO

    text = (REPO / "reports" / "README.md").read_text()
    folders = {}
    for match in re.finditer(r"^- `([a-z-]+)/([^`]*)`(.*(?:\n  .*)*)", text, flags=re.M):
        folder, first, rest = match.groups()
        folders[folder] = ([first] if first else []) + re.findall(r"`([\w.-]+\.(?:txt|dat|csv|json|html))`", rest)
    assert set(folders) == {"truss", "ft-matrix", "fit-temperature", "check-joints", "ft-insitu", "payload"}, folders
    for folder, names in folders.items():
        assert names, folder
        for name in names:
            assert (demo / folder / name).is_file(), (folder, name)
    assert {"matrix_SIM.txt", "calibrationDataSIM.dat"} <= set(folders["ft-matrix"])


def _table(page: Path, title: str) -> tuple[list[str], list[list[str]], str]:
    """The columns, rows (cell texts) and caption of the report table headed `title`."""
    import html

    text = page.read_text()
    found = re.search(r"<h2>" + re.escape(html.escape(title)) + r"</h2>\n(?:<p>(.*?)</p>\n)?(.*?)</table>", text,
                      flags=re.S)
    assert found, (page, title)
    cells = lambda row, tag: [html.unescape(c) for c in re.findall(rf"<{tag}[^>]*>(.*?)</{tag}>", row, flags=re.S)]  # noqa: E731
    rows = re.findall(r"<tr>(.*?)</tr>", found.group(2), flags=re.S)
    return cells(rows[0], "th"), [cells(row, "td") for row in rows[1:]], html.unescape(found.group(1) or "")


def test_the_comparison_with_the_prior_names_its_units(demo):
    """Issue 24.5: each row of the ft-matrix comparison is in its component's unit."""
    columns, rows, caption = _table(demo / "ft-matrix" / "report.html",
                                    "Comparison with the prior matrix calibrationDataSIM.dat")
    assert columns == ["component", "RMS prediction difference", "prior residual RMS"]
    assert [row[0] for row in rows] == ["fx [N]", "fy [N]", "fz [N]", "tx [N m]", "ty [N m]", "tz [N m]"]
    assert "N for forces, N m for torques" in caption


def test_the_thermal_drift_columns_name_their_units(demo):
    """Issue 24.5: every drift column of the fit-temperature table says uV/V per C."""
    columns, rows, _ = _table(demo / "fit-temperature" / "report.html", "Compensation per channel")
    for name in ("drift before", "drift after", "drift parts", "p95 tolerance"):
        assert f"{name} [uV/V/C]" in columns, columns
    assert "Rs part [ohm]" in columns and "Rp part [ohm]" in columns
    assert len(rows) == 9


def test_the_index_explains_every_failed_check(demo):
    """Issue 24.6: the index's "why" gives one reason per failed check of each procedure
    (check-joints fails three: the elbow's RMS and gain errors, the shoulder yaw's gain)."""
    import html
    import json

    from calib.procedures.demo import EXPECTED_FAILURES

    index = html.unescape((demo / "index.html").read_text())
    for name in REPORTS:
        failed = [c["name"] for c in json.loads((demo / name / "result.json").read_text())["checks"] if not c["pass"]]
        for check in failed:
            assert f"<li>{check}: {EXPECTED_FAILURES[name][check]}</li>" in index, (name, check)
        assert set(failed) == set(EXPECTED_FAILURES.get(name, {})), name  # no reason for a check that passed
    assert "elbow gain error: the elbow's own gain is 1.04, and the same payload adds 9 % to its torque" in index
    assert index.count("On purpose:") == 2 and "NOT expected" not in index


def test_an_unexpected_failure_is_named_as_such():
    from calib.procedures.demo import why_failed

    assert why_failed("check-joints", ["elbow RMS error", "wrist gain error"]) == (
        "elbow RMS error: the elbow has a 0.6 N m stiction band (RMS error above 0.3 N m)",
        "wrist gain error: NOT expected of the shipped data")
    assert why_failed("ft-matrix", []) == ()


def test_the_insitu_report_reads_as_sentences_and_leaves_out_a_prior_that_removes_no_offset(demo):
    """Issue 24.7 and 24.10: the identifiability note is a sentence; the demo's prior (a
    matrix_<SN>.txt, no tare) removes no offset, so its "as given" error (36 N on fy, with
    the raw counts' offset in it) is not shown: the table compares the refitted prior and the new fit."""
    import html

    page = demo / "ft-insitu" / "report.html"
    text = html.unescape(page.read_text())
    assert "<p>Identifiability: the log excites every wrench direction.</p>" in text
    columns, rows, _ = _table(page, "RMS error per component")
    assert columns == ["component", "prior + refitted offset", "new fit"]
    assert [row[0] for row in rows] == ["fx [N]", "fy [N]", "fz [N]", "tx [N m]", "ty [N m]", "tz [N m]"]
    assert ("The prior as given is not shown: it removes no offset (raw counts keep the ADC's offset, and the prior "
            "has no tare), so its error holds that offset and says little of the matrix") in text
    assert "prior as given 36" not in text and "prior + refitted offset 0.3078" in text  # the fy check's detail


def test_the_demo_identifies_the_shipped_tool(demo):
    """Issue 24.4: the demo also runs payload, on the shipped bag of a Panda with a 1.2 kg
    tool; each identified parameter lies within 5 standard errors of the truth the bag was
    written from (an ATI Axia80's noise: 0.25 N, 0.01 N m per sample and 0.15 N, 0.002 N m
    per held pose)."""
    import json

    from calib.resources import datasets_dir

    truth = json.loads((datasets_dir() / "payload" / "truth.json").read_text())
    found = json.loads((demo / "payload" / "result.json").read_text())
    assert found["pass"] and found["n_poses"] == 6
    for key in ("mass_kg", "com_m", "force_bias_n", "torque_bias_nm"):
        error = np.atleast_1d(np.subtract(found[key], truth[key]))
        assert np.all(np.abs(error) < 5 * np.atleast_1d(found["std"][key])), (key, error, found["std"][key])
    assert "payload/report.html" in (demo / "index.html").read_text()


def test_the_shipped_panda_is_example_robot_datas_without_its_meshes():
    """datasets/payload/panda.urdf: the same joints, placements, limits and inertias as
    the example-robot-data original (a test dependency), with no mesh left to resolve."""
    import pinocchio as pin

    from calib.resources import datasets_dir
    from helpers import example_robot

    shipped = datasets_dir() / "payload" / "panda.urdf"
    assert "<mesh" not in shipped.read_text() and "package://" not in shipped.read_text()
    ours, theirs = (pin.buildModelFromUrdf(str(path)) for path in (shipped, example_robot("panda_description/urdf/panda.urdf")))
    assert list(ours.names) == list(theirs.names) and ours.nq == theirs.nq == 9
    np.testing.assert_array_equal(ours.lowerPositionLimit, theirs.lowerPositionLimit)
    np.testing.assert_array_equal(ours.upperPositionLimit, theirs.upperPositionLimit)
    for a, b in zip(ours.inertias, theirs.inertias):
        np.testing.assert_array_equal(a.toDynamicParameters(), b.toDynamicParameters())
    for a, b in zip(ours.jointPlacements, theirs.jointPlacements):
        np.testing.assert_array_equal(a.homogeneous, b.homogeneous)
    assert [f.name for f in ours.frames] == [f.name for f in theirs.frames]
