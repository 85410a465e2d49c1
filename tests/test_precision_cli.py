"""``python -m carom precision``: the work-precision run writes its JSON, PNG and table."""

from __future__ import annotations

import importlib.util
import json
import os
import re
import struct
import subprocess
import sys

import carom._precision as precision
import pytest
from carom import stress

REQUIRED = {
    "method": str,
    "case": str,
    "median_error": (float, type(None)),
    "max_error": (float, type(None)),
    "ns_per_impact": (float, type(None)),
    "batch_size": int,
    "threads": int,
    "failed_fraction": float,
}


def _fmt(x, spec=".1e") -> str:
    return "—" if x is None else format(x, spec)


def test_quick_run_writes_json_png_and_table(tmp_path, capsys):
    out = tmp_path / "wp"
    assert precision.main(["--out", str(out), "--quick", "--seed", "3"]) == 0
    records = json.loads((out / "work_precision.json").read_text())
    assert isinstance(records, list)
    assert {r["method"] for r in records} == set(precision.METHODS)
    assert {r["case"] for r in records} == set(stress.SUITE)
    assert len(records) == len(precision.METHODS) * len(stress.SUITE)
    table = capsys.readouterr().out
    printed = {}
    for line in table.splitlines():
        cells = re.split(r"\s{2,}", line.strip())
        if len(cells) >= 7 and cells[0] in stress.SUITE:
            printed[(cells[0], cells[1])] = cells
    for r in records:
        for key, kind in REQUIRED.items():
            assert isinstance(r[key], kind), (key, r)
        assert r["batch_size"] == precision.QUICK["size"]
        assert r["threads"] == (1 if r["method"] == "reference" else len(os.sched_getaffinity(0)))
        assert r["n_truth"] == precision.QUICK["truth"]
        assert r["target_error"] == stress.make(r["case"], size=8).targets.get("error")
        if r["ns_per_impact"] is None:
            assert "error_message" in r
            continue
        assert r["ns_per_impact"] > 0
        ok = r["statuses"].get("OK", 0)
        assert r["failed_fraction"] == pytest.approx(1 - ok / r["batch_size"]), r
        meets = (
            r["target_error"] is not None
            and r["max_error"] is not None
            and r["max_error"] <= r["target_error"]
            and r["failed_fraction"] == 0
        )
        assert r["meets_target"] is meets, r
        # the printed row says the record's errors, time and verdict
        row = printed[(r["case"], r["method"])]
        assert row[2:5] == [
            _fmt(r["median_error"]),
            _fmt(r["max_error"]),
            _fmt(r["ns_per_impact"], ".0f"),
        ], row
        if r["target_error"] is not None:
            assert row[-1] == ("yes" if meets else "no"), row
    default = {r["case"]: r for r in records if r["method"] == "reflect"}
    assert default["grazing-1e-15"]["max_error"] < 1e-13
    assert default["near-redundant-1e-9"]["failed_fraction"] == 0.0
    # the picture: one 4.2 x 3.3 in panel per case and one for the legend, 4 across, 110 dpi
    png = (out / "work_precision.png").read_bytes()
    assert png.startswith(b"\x89PNG")
    width, height = struct.unpack(">II", png[16:24])
    rows = -(-(len(stress.SUITE) + 1) // 4)
    assert (width, height) == (round(4.2 * 4 * 110), round(3.3 * rows * 110))


def test_subset_and_options(tmp_path, capsys):
    out = tmp_path / "sub"
    rc = precision.main(
        [
            "--out",
            str(out),
            "--quick",
            "--cases",
            "benign",
            "grazing-1e-12",
            "--methods",
            "reflect",
            "schur",
            "--size",
            "100",
            "--threads",
            "1",
        ]
    )
    assert rc == 0
    records = json.loads((out / "work_precision.json").read_text())
    assert [(r["case"], r["method"]) for r in records] == [
        ("benign", "reflect"),
        ("benign", "schur"),
        ("grazing-1e-12", "reflect"),
        ("grazing-1e-12", "schur"),
    ]
    assert all(r["batch_size"] == 100 and r["threads"] == 1 for r in records)
    with pytest.raises(SystemExit):
        precision.main(["--cases", "no-such-case"])
    capsys.readouterr()


@pytest.mark.skipif(
    importlib.util.find_spec("carom._bench") is None, reason="python -m carom needs carom._bench"
)
def test_module_entry_point(tmp_path):
    out = tmp_path / "cli"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "carom",
            "precision",
            "--out",
            str(out),
            "--quick",
            "--cases",
            "free",
            "--methods",
            "reflect",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert "free" in proc.stdout
    assert json.loads((out / "work_precision.json").read_text())[0]["case"] == "free"
    assert (out / "work_precision.png").stat().st_size > 0


def _records_where_auto_equals_reflect():
    cases = ["benign", "grazing-1e-15"]
    recs = []
    for case in cases:
        for i, method in enumerate(precision.METHODS):
            same = method in ("auto (default)", "reflect")
            recs.append(
                {
                    "method": method,
                    "case": case,
                    "m": 8,
                    "k": 3,
                    "dtype": "float64",
                    "batch_size": 100,
                    "target_error": 1e-14,
                    "median_error": 1e-16 if same else 1e-15 * (i + 1),
                    "max_error": 3e-16 if same else 2e-15 * (i + 1),
                    "ns_per_impact": 400.0 if same else 100.0 * (i + 1),
                    "failed_fraction": 0.0,
                }
            )
    return cases, recs


def test_default_method_is_drawn_on_top_and_visible():
    """Where auto (the default) and reflect give the same point, auto's marker is drawn
    above every other (hollow and larger), so both show."""
    pytest.importorskip("matplotlib")
    import matplotlib.pyplot as plt

    cases, recs = _records_where_auto_equals_reflect()
    fig = precision.figure(recs)
    try:
        panels = [ax for ax in fig.axes if ax.get_title()]
        assert len(panels) == len(cases)
        for ax in panels:
            markers = {line.get_gid(): line for line in ax.get_lines() if line.get_gid()}
            assert set(markers) == set(precision.METHODS)
            auto, others = markers.pop("auto (default)"), markers.values()
            assert all(auto.get_zorder() > m.get_zorder() for m in others)
            assert auto.get_markerfacecolor() == "none"
            assert auto.get_markersize() > markers["reflect"].get_markersize()
            # drawn after every other method's artists, too
            lines = ax.get_lines()
            assert lines.index(auto) > max(lines.index(m) for m in others)
    finally:
        plt.close(fig)


def test_without_matplotlib_writes_json_and_table_and_says_what_it_skipped(tmp_path):
    """No matplotlib: the JSON and the table, and a note naming what to install at the
    start and at the end, rather than a traceback after the whole run."""
    out = tmp_path / "nompl"
    code = (
        "import sys; sys.modules['matplotlib'] = None\n"
        "from carom.__main__ import main\n"
        f"sys.exit(main(['precision', '--out', {str(out)!r}, '--quick', '--cases', 'free', "
        "'--methods', 'reflect']))"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False
    )
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stdout.strip().splitlines()
    for line in (lines[0], lines[-1]):
        assert "matplotlib is not installed" in line and "pip install 'carom[plot]'" in line
    assert json.loads((out / "work_precision.json").read_text())[0]["case"] == "free"
    assert not (out / "work_precision.png").exists()
    assert "free" in proc.stdout and "reflect" in proc.stdout
