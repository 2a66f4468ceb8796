"""``field bench fusion --quick --json`` writes rows with the documented keys."""

import json
import subprocess
import sys
from pathlib import Path

KEYS = {
    "scenario", "mode", "robot", "variable", "rmse_vs_centralized", "rmse_vs_truth",
    "trace_ratio", "nees_mean", "nees_above_pct", "nees_below_pct", "bytes_per_message",
    "bytes_homogeneous", "max_info_error_vs_centralized", "time_per_fusion_step_s",
    "centralized_nees_mean", "centralized_nees_above_pct",
}


def test_bench_fusion_quick_json(tmp_path: Path) -> None:
    out = tmp_path / "not-yet" / "fusion.json"  # the directory is made
    field = Path(sys.executable).parent / "field"
    subprocess.run([str(field), "bench", "fusion", "--quick", "--json", str(out)], check=True,
                   timeout=240, capture_output=True)
    data = json.loads(out.read_text())
    assert {"cpu", "cores", "python", "numpy"} <= set(data["machine"])
    rows = data["rows"]
    assert {r["scenario"] for r in rows} == {"2T_2A", "5T_3A", "cycle3", "100T_5A"}
    for row in rows:
        assert set(row) >= KEYS
        assert 0.0 < row["time_per_fusion_step_s"] < 60.0  # the exchange, timed
    # exact in one round per step only where the diameter is 1 (2T_2A; 5T_3A lags a step);
    # with ``diameter`` rounds per step exact on every tree
    exact = [r for r in rows if (r["mode"] == "hs_cf_augmented" and r["scenario"] == "2T_2A")
             or r["mode"] == "hs_cf_augmented_diameter"]
    assert {r["scenario"] for r in exact} == {"2T_2A", "5T_3A", "100T_5A"}
    assert max(r["max_info_error_vs_centralized"] for r in exact) <= 1e-9
    # the yardstick's own NEES is reported per robot: an exact mode's equals it
    assert max(abs(r["robot_nees_mean"] - r["centralized_nees_mean"]) for r in exact) < 1e-6
    assert min(r["centralized_nees_mean"] for r in rows) > 0.0
    lag = [r for r in rows if r["mode"] == "hs_cf_augmented" and r["scenario"] == "5T_3A"]
    assert max(r["max_info_error_vs_centralized"] for r in lag) > 1e-2
    # wire bytes (32-byte header included) and payload doubles (§10: 96.3 % for 5T_3A)
    saved = {r["scenario"]: r["bytes_saved_pct"] for r in rows if r["mode"] == "hs_cf"}
    payload = {r["scenario"]: r["payload_saved_pct"] for r in rows if r["mode"] == "hs_cf"}
    assert round(payload["5T_3A"], 1) == 96.3 and saved["5T_3A"] > 95.3
    assert saved["100T_5A"] >= 99.5 and payload["100T_5A"] >= 99.5
    assert any("cycle3/hs_cf" in h for h in data["hazards"])
    assert out.with_suffix(".md").exists()
