"""The benchmark still runs (tiny sizes, no timing assertions)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
@pytest.mark.subprocess
def test_bench_quick_runs_and_writes_json(tmp_path):
    out = tmp_path / "bench.json"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-m", "warp_pcisph", "bench", "--quick", "--json", str(out),
                           "--threads", "2"], capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    data = json.loads(out.read_text())
    cases = [r["case"] for r in data["rows"]]
    assert cases[:5] == ["dam_break", "dam_break", "dam_break", "wcsph_vs_pcisph", "wcsph_vs_pcisph"]
    assert [r["method"] for r in data["rows"][:5]] == ["pcisph", "pcisph", "dfsph", "pcisph", "wcsph"]
    assert [r["threads"] for r in data["rows"][:3]] == [1, 2, 2]
    assert data["rows"][2]["mean_divergence_iterations"] >= 1 and data["rows"][2]["max_compression_pct"] <= 1.0 + 1e-6
    assert any(c.startswith("scaling_") for c in cases)
    assert cases[-4:] == ["dam_break_2d", "dam_break_2d_a0.1", "wcsph_vs_pcisph_2d", "wcsph_vs_pcisph_2d"]
    for r in data["rows"]:
        assert "error" not in r, r
        assert r["steps"] > 0 and r["wall_s"] > 0 and r["fluid_particles"] > 0
        assert r["escaped"] == 0
    pci = data["rows"][0]
    assert pci["mean_iterations"] >= 3 and pci["max_compression_pct"] <= 1.0 + 1e-6
    assert set(data["ratios"]) >= {"threads_speedup", "dfsph_over_pcisph_wall", "pcisph_over_wcsph_speedup",
                                   "scaling_max_over_min_time_per_particle_step", "pcisph_over_wcsph_speedup_2d",
                                   "dam_break_2d_a0.1_over_a0.3_wall_per_simulated_s"}
    assert "| case |" in proc.stdout  # the table header


@pytest.mark.subprocess
def test_bench_rejects_unknown_case(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-m", "warp_pcisph", "bench", "nope", "--json", str(tmp_path / "b.json")],
                          capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 2
    assert "case: unknown benchmark case 'nope'" in proc.stderr
