"""``python -m carom precision``: the work-precision run writes its JSON, PNG and table."""

from __future__ import annotations

import importlib.util
import json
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


def test_quick_run_writes_json_png_and_table(tmp_path, capsys):
    out = tmp_path / "wp"
    assert precision.main(["--out", str(out), "--quick", "--seed", "3"]) == 0
    records = json.loads((out / "work_precision.json").read_text())
    assert isinstance(records, list)
    assert {r["method"] for r in records} == set(precision.METHODS)
    assert {r["case"] for r in records} == set(stress.SUITE)
    assert len(records) == len(precision.METHODS) * len(stress.SUITE)
    for r in records:
        for key, kind in REQUIRED.items():
            assert isinstance(r[key], kind), (key, r)
        assert 0.0 <= r["failed_fraction"] <= 1.0
        assert r["batch_size"] == precision.QUICK["size"]
        assert r["threads"] >= 1
        if r["ns_per_impact"] is None:
            assert "error_message" in r
        else:
            assert r["ns_per_impact"] > 0
    default = {r["case"]: r for r in records if r["method"] == "reflect"}
    assert default["grazing-1e-15"]["max_error"] < 1e-13
    assert default["near-redundant-1e-9"]["failed_fraction"] == 0.0
    png = (out / "work_precision.png").read_bytes()
    assert png.startswith(b"\x89PNG") and len(png) > 20_000
    table = capsys.readouterr().out
    for name in precision.METHODS:
        assert name in table
    assert "near-redundant-1e-9" in table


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
