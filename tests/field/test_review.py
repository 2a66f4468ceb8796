"""``field review``: a synthetic run with known errors gives a report with the expected numbers.

The run (two robots, three target tracks, 20 s) is built with the real RunRecorder:

- husky1's SLAM pose is truth + (0.3, 0.4) m with covariance diag(0.09, 0.16): RMSE 0.5 m,
  NEES exactly 2 at every stamp; husky2's is truth + (0.6, 0.8) m with zero covariance
  (RMSE 1.0 m, NEES undefined);
- husky1 estimates T1 and T2 as truth + N(0, P) draws (mean NEES ≈ 4, position RMSE ≈
  √(P_XX + P_YY)); husky2 estimates T1 with a deterministic error of 1σ or 4σ in X,
  alternately (NEES 1 or 16: mean 8.5, 50 % above the 11.14 bound, RMSE √8.5);
- estimates sit between the 10 Hz truth samples (linear truth: interpolation is exact),
  and one estimate after the end of the truth is not compared;
- links, diagnostics with a 3 s lidar WARN period, raw frames at known rates.
"""

from __future__ import annotations

import json
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from field.cli import main
from field.log_types import typestore
from field.recorder import RunRecorder
from field.review import Health, Track, compare, load_run, pose_comparison
from field.review_plots import covariance_ellipse

T0, DURATION = 100.0, 20.0
TRUTH_STAMPS = T0 + np.arange(0.0, DURATION + 1e-9, 0.1)
EST_STAMPS = T0 + 0.05 + np.arange(0.0, DURATION - 0.1, 0.2)  # between truth samples
P_RANDOM = np.diag([0.04, 0.01, 0.09, 0.01])
P_FIXED = np.diag([1.0, 0.25, 1.0, 0.25])


def target_truth(tid: str, t: float) -> np.ndarray:
    s = t - T0
    x0, vx, y0, vy = {"T1": (0.0, 0.5, 10.0, -0.2), "T2": (-5.0, 0.1, -3.0, 0.4)}[tid]
    return np.array([x0 + vx * s, vx, y0 + vy * s, vy])


def robot_truth(name: str, t: float) -> np.ndarray:
    s = t - T0
    return np.array([s * 0.4, 2.0, 0.0]) if name == "husky1" else np.array([-2.0, s * 0.3, 0.0])


def write_run(run_dir: Path) -> None:
    rng = np.random.default_rng(7)
    run_dir.mkdir()
    (run_dir / "config.yaml").write_text("robot: husky1\nfusion: {rule: hs_cf}\n")
    (run_dir / "summary.json").write_text(json.dumps({"steps": 100, "verdict": "pass"}))
    pose_cov = np.zeros((6, 6))
    pose_cov[:2, :2] = np.diag([0.09, 0.16])
    with RunRecorder(run_dir / "run.mcap") as rec:
        for t in TRUTH_STAMPS:
            for name in ("husky1", "husky2"):
                rec.truth_pose(name, t, robot_truth(name, t), [0, 0, 0, 1])
            for tid in ("T1", "T2"):
                rec.truth_target(tid, t, target_truth(tid, t))
        for i, t in enumerate([*EST_STAMPS, T0 + DURATION + 0.5]):
            rec.odometry(
                "husky1",
                t,
                robot_truth("husky1", t) + np.array([0.3, 0.4, 0.0]),
                [0, 0, 0, 1],
                pose_cov,
            )
            rec.odometry(
                "husky2", t, robot_truth("husky2", t) + np.array([0.6, 0.8, 0.0]), [0, 0, 0, 1]
            )
            for tid in ("T1", "T2"):
                noise = rng.multivariate_normal(np.zeros(4), P_RANDOM)
                rec.target("husky1", tid, t, target_truth(tid, t) + noise, P_RANDOM, "hs_ci")
            error = [1.0 if i % 2 == 0 else 4.0, 0.0, 0.0, 0.0]
            rec.target("husky2", "T1", t, target_truth("T1", t) + error, P_FIXED, "conservative")
        for k in range(20):
            t = T0 + 0.5 + k
            rec.link(
                "husky1",
                t,
                peer="husky2",
                direction="out",
                kind="hs_cf",
                seq=k,
                epoch=1,
                bytes=140,
                bytes_homogeneous=3000,
                status="sent",
                data=b"\x00" * 140,
            )
            status = "replayed" if k in (4, 9) else "accepted"
            rec.link(
                "husky2",
                t + 0.01,
                peer="husky1",
                direction="in",
                kind="hs_cf",
                seq=k,
                epoch=1,
                bytes=140,
                bytes_homogeneous=3000,
                status=status,
            )
        for k in range(21):
            t = T0 + k
            lidar_ok = not 5 <= k < 8
            rec.health(
                "husky1",
                t,
                {
                    "lidar": {"ok": lidar_ok, "reason": "silent"},
                    "engine": {"ok": True, "keyframes": k},
                },
            )
            rec.health("husky2", t, {"base": {"ok": True}})
        for k in range(1000):  # lidar 50 Hz, silent from 5 s to 8 s (the WARN period)
            if not 250 <= k < 400:
                rec.raw("husky1", "lidar", T0 + 0.02 * k, b"\x01" * 32)
        vector = typestore().types["geometry_msgs/msg/Vector3"]
        rec.write(
            "/husky1/cmd_vel_debug",
            "geometry_msgs/msg/Vector3",
            T0 + 1.0,
            vector(x=1.0, y=0.0, z=0.0),
        )
        for t in T0 + np.arange(0.0, DURATION, 0.1):
            rec.raw("husky1", "base", t, b"\x02" * 8)
            rec.raw("husky2", "base", t, b"\x02" * 8)


class _Tables(HTMLParser):
    """Cell texts of every <table id=...>, and the src of every <img>."""

    def __init__(self) -> None:
        super().__init__()
        self.tables: dict[str, list[list[str]]] = {}
        self.images: list[str] = []
        self._table: str | None = None
        self._cell: list[str] | None = None

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        if tag == "table":
            self._table = a["id"]
            self.tables[self._table] = []
        elif tag == "tr" and self._table:
            self.tables[self._table].append([])
        elif tag in ("td", "th"):
            self._cell = []
        elif tag == "img":
            self.images.append(a["src"] or "")

    def handle_endtag(self, tag: str) -> None:
        if tag == "table":
            self._table = None
        elif tag in ("td", "th") and self._cell is not None and self._table:
            self.tables[self._table][-1].append("".join(self._cell))
            self._cell = None

    def handle_data(self, data: str) -> None:
        if self._cell is not None:
            self._cell.append(data)


def rows_by_key(table: list[list[str]], width: int) -> dict[tuple[str, ...], dict[str, str]]:
    header, *rows = table
    return {tuple(r[:width]): dict(zip(header, r, strict=True)) for r in rows}


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str, _Tables]:
    run_dir = tmp_path_factory.mktemp("runs") / "run1"
    write_run(run_dir)
    assert main(["review", str(run_dir)]) == 0
    text = (run_dir / "report.html").read_text()
    parser = _Tables()
    parser.feed(text)
    return run_dir, text, parser


def test_report_is_self_contained_with_all_figures(report: tuple[Path, str, _Tables]) -> None:
    _, text, parsed = report
    assert "http://" not in text and "https://" not in text
    assert len(parsed.images) == 5
    assert all(src.startswith("data:image/png;base64,") for src in parsed.images)
    for name in ("trajectories", "errors", "nees", "links", "health"):
        assert f'id="fig-{name}"' in text
    assert "&quot;verdict&quot;: &quot;pass&quot;" in text  # summary.json shown
    assert "fusion: {rule: hs_cf}" in text  # config shown
    assert "topic /husky1/cmd_vel_debug (1 messages) is not part of this review" in text


def test_robot_table(report: tuple[Path, str, _Tables]) -> None:
    robots = rows_by_key(report[2].tables["robots"], 1)
    h1, h2 = robots[("husky1",)], robots[("husky2",)]
    assert h1["poses"] == str(len(EST_STAMPS) + 1)
    assert h1["pose RMSE xy [m]"] == "0.500" and h1["pose mean NEES"] == "2.00"
    assert h1["% above bound"] == "0.0"
    assert h2["pose RMSE xy [m]"] == "1.000" and h2["pose mean NEES"] == "—"
    assert (h1["frames out"], h1["bytes out"], h1["homogeneous bytes out"]) == (
        "20",
        "2800",
        "60000",
    )
    assert (h2["frames in"], h2["bytes in"], h2["rejected"]) == ("20", "2800", "2")
    assert h1["WARN time [s]"] == "3.0" and h2["WARN time [s]"] == "0.0"


def test_target_table(report: tuple[Path, str, _Tables]) -> None:
    targets = rows_by_key(report[2].tables["targets"], 2)
    assert set(targets) == {("husky1", "T1"), ("husky1", "T2"), ("husky2", "T1")}
    fixed = targets[("husky2", "T1")]
    assert fixed["estimates"] == str(len(EST_STAMPS) + 1)
    assert fixed["compared"] == str(len(EST_STAMPS))  # the one after the truth ends is not
    assert fixed["mean NEES"] == "8.50" and fixed["% above bound"] == "50.0"
    assert fixed["RMSE position [m]"] == f"{np.sqrt(8.5):.3f}"
    assert fixed["RMSE velocity [m/s]"] == "0.000" and fixed["mode"] == "conservative"
    n = len(EST_STAMPS)
    for tid in ("T1", "T2"):
        row = targets[("husky1", tid)]
        assert float(row["mean NEES"]) == pytest.approx(4.0, abs=3 * np.sqrt(8 / n))
        assert float(row["RMSE position [m]"]) == pytest.approx(np.sqrt(0.13), rel=0.15)
        assert float(row["RMSE velocity [m/s]"]) == pytest.approx(np.sqrt(0.02), rel=0.15)
        assert float(row["% above bound"]) < 10.0


def test_health_table_rates(report: tuple[Path, str, _Tables]) -> None:
    health = rows_by_key(report[2].tables["health"], 2)
    lidar = health[("husky1", "lidar")]
    assert (lidar["WARN periods"], lidar["WARN time [s]"]) == ("1", "3.0")
    assert lidar["last message / mean rate"] == "ok"
    assert health[("husky1", "raw/lidar")]["messages"] == str(1000 - 150)
    assert health[("husky2", "raw/base")]["last message / mean rate"] == "10.0 /s"


def test_out_option_and_loader(report: tuple[Path, str, _Tables], tmp_path: Path) -> None:
    run_dir = report[0]
    out = tmp_path / "elsewhere.html"
    assert main(["review", str(run_dir), "--out", str(out)]) == 0 and out.is_file()
    log, config, summary = load_run(run_dir)
    assert log.t0 == pytest.approx(T0) and log.duration == pytest.approx(DURATION + 0.5)
    assert config is not None and summary == {"steps": 100, "verdict": "pass"}
    c = pose_comparison(log, "husky1")
    assert c is not None and np.allclose(c.error, [0.3, 0.4]) and np.allclose(c.nees, 2.0)


def test_missing_directory(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "nope"
    assert main(["review", str(missing)]) == 2
    err = capsys.readouterr().err
    assert str(missing) in err and "no such directory" in err


def test_missing_log(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "config.yaml").write_text("robot: x\n")
    assert main(["review", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert str(tmp_path) in err and "run.mcap is missing" in err
    assert not (tmp_path / "report.html").exists()


@pytest.mark.parametrize("content", [b"not an mcap file at all", "truncated"])
def test_unreadable_log(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], content: bytes | str
) -> None:
    log = tmp_path / "run.mcap"
    if content == "truncated":
        with RunRecorder(log) as rec:
            for k in range(50):
                rec.raw("r1", "base", float(k), b"\x00" * 64)
        log.write_bytes(log.read_bytes()[:400])
    else:
        log.write_bytes(content)
    assert main(["review", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert str(log) in err and "run log" in err
    if content == "truncated":
        assert "no complete message before the cut" in err


def test_truncated_log_is_reviewed_up_to_the_cut(
    report: tuple[Path, str, _Tables], tmp_path: Path
) -> None:
    """A run that crashed while finishing its log: the messages before the cut are reviewed."""
    run_dir = tmp_path / "crashed"
    run_dir.mkdir()
    data = (report[0] / "run.mcap").read_bytes()
    (run_dir / "run.mcap").write_bytes(data[: len(data) * 2 // 3])
    assert main(["review", str(run_dir)]) == 0
    text = (run_dir / "report.html").read_text()
    assert "is truncated (the run did not finish its log)" in text
    assert "config.yaml is missing" in text
    log, _, _ = load_run(run_dir)
    full, _, _ = load_run(report[0])
    assert log.counts == full.counts  # the cut fell after the (single) chunk: nothing lost
    assert log.path == run_dir / "run.mcap"


def test_warn_periods_and_interpolation() -> None:
    h = Health(np.array([0.0, 1.0, 2.0, 3.0, 4.0]), np.array([0, 1, 1, 0, 1]), [""] * 5, [{}] * 5)
    assert h.warn_periods(t_end=6.0) == [(1.0, 3.0), (4.0, 6.0)]
    truth = Track(np.array([0.0, 1.0, 2.0]), np.array([[0.0, 0.0], [1.0, 2.0], [2.0, 4.0]]))
    est = Track(
        np.array([0.5, 1.5, 2.5]),
        np.array([[0.5, 1.0], [1.5, 3.5], [9.0, 9.0]]),
        np.stack([np.eye(2)] * 3),
    )
    c = compare(est, truth)
    assert np.allclose(c.t, [0.5, 1.5]) and np.allclose(c.error, [[0, 0], [0, 0.5]])
    assert np.allclose(c.nees, [0.0, 0.25]) and c.bounds[1] == pytest.approx(7.3778, abs=1e-3)


def test_covariance_ellipse_axes() -> None:
    e = covariance_ellipse(np.array([1.0, 2.0]), np.array([[4.0, 0.0], [0.0, 1.0]]))
    assert e is not None and (e.width, e.height) == pytest.approx((8.0, 4.0))
    assert abs(e.angle) % 180 == pytest.approx(0.0, abs=1e-9)
    assert covariance_ellipse(np.zeros(2), np.zeros((2, 2))) is None
