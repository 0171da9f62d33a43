"""The comparison report (sim/report.py): the verdict leads and is computed from the results, the grid heat maps
share one colour scale, the path plots name every mark and have the world's aspect, nothing is clipped.

Everything here is fed synthetic results (metrics and traces written by hand), so the expected sentences are
known and no simulation runs."""

from __future__ import annotations

import dataclasses
import struct

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pytest  # noqa: E402

from mpc_wall.sim import report  # noqa: E402
from mpc_wall.sim.scenarios import make_scenario  # noqa: E402

TITLE = "# MPC vs PD wall following: offline comparison"


def metrics(scenario: str, controller: str, group: str = "suite", **kw) -> dict:
    """A run's metrics as sim.metrics.summarise writes them (the values that matter given in kw)."""
    m = {"scenario": scenario, "controller": controller, "group": group, "desired_distance": 1.0, "velocity": 1.0,
         "duration": 10.0, "end_reason": "finished", "mean_abs_error": 0.05, "rms_error": 0.06, "max_abs_error": 0.2,
         "cumulative_abs_error": 0.5, "corners_total": 0, "corners_passed": 0, "post_corner_error": None,
         "settling_time": None, "safety_stops": 0, "safety_reasons": {}, "min_clearance": 0.8, "collision": False,
         "completed": True, "steering_rate_rms": 0.3, "lateral_jerk_rms": 2.0, "latency_ms_mean": 0.3,
         "latency_ms_p95": 0.5, "grader_score": 0.99, "sources": {controller: 1.0}, "planned_stop": False,
         "failed": False}
    m.update(kw)
    return m


def run(m: dict, trace: dict | None = None) -> dict:
    return {"metrics": m, "trace": trace}


def synthetic_suite() -> list[dict]:
    """Two scenarios. corner: the MPC tracks better (0.01 vs 0.05 m) but passes the wall ahead closer
    (0.70 vs 0.85 m) while the PD spends 10 % of its scans in front_turn; hall: 0.02 vs 0.08 m. The MPC is slower
    everywhere (2.0 vs 0.2 ms)."""
    return [
        run(metrics("corner", "pd", mean_abs_error=0.05, min_clearance=0.85, corners_total=1, latency_ms_mean=0.2,
                    sources={"pd": 0.9, "front_turn": 0.1})),
        run(metrics("corner", "mpc", mean_abs_error=0.01, min_clearance=0.70, corners_total=1, latency_ms_mean=2.0,
                    latency_ms_p95=6.0)),
        run(metrics("hall", "pd", mean_abs_error=0.08, latency_ms_mean=0.2)),
        run(metrics("hall", "mpc", mean_abs_error=0.02, latency_ms_mean=2.0, latency_ms_p95=5.0,
                    sources={"mpc": 0.9, "mpc_shifted": 0.1})),
    ]


def test_the_verdict_is_first_after_the_title(tmp_path):
    path = tmp_path / "report.md"
    report.write_markdown(path, synthetic_suite(), ["pd", "mpc"], ["a note"])
    lines = path.read_text().splitlines()
    assert lines[0] == TITLE
    headings = [ln for ln in lines if ln.startswith("## ")]
    assert headings[0] == "## Verdict"
    assert [ln for ln in lines[1:] if ln.strip()][0] == "## Verdict"  # nothing between the title and it
    assert headings.index("## Verdict") < headings.index("## Runs and definitions") < headings.index("## Scenario suite")
    body = "\n".join(lines)
    assert body.index("- a note") > body.index("## Runs and definitions")


def test_the_verdict_names_the_winner_of_each_metric_from_the_results():
    text = "\n".join(report.verdict(synthetic_suite(), ["pd", "mpc"]))
    # mean |error|: 0.015 vs 0.065 m -> the MPC, 4.3x
    assert ("- **mean |error|** (lower is better): **mpc** wins (mpc 0.015 m, pd 0.065 m; best in: pd 0, mpc 2, "
            "tie 0 of 2); MPC 4.3x lower than PD.") in text
    # latency: 2.0 vs 0.2 ms -> the PD, and the MPC's loss is called one
    assert ("- **controller latency (mean)** (lower is better): **pd** wins (pd 0.200 ms, mpc 2.000 ms; best in: "
            "pd 2, mpc 0, tie 0 of 2); MPC 10.0x higher than PD (worse).") in text
    # equal values are a tie, not a win
    assert "- **steering rate RMS** (lower is better): even: **pd**, **mpc**" in text
    # minimum clearance: 0.750 vs 0.825 m mean -> the PD
    assert "- **minimum clearance** (higher is better): **pd** wins (pd 0.825 m, mpc 0.750 m" in text


def test_the_verdict_leads_with_mpc_wins_losses_and_why():
    lines = report.verdict(synthetic_suite(), ["pd", "mpc"])
    assert lines[0].startswith("- **MPC vs PD** over 2 scenario(s): the MPC is better on 1 of 9 metrics "
                               "(mean |error|), worse on 2 (minimum clearance, controller latency (mean))")
    text = "\n".join(lines)
    assert ("- **Where the MPC wins most** (mean |error|, MPC vs PD): hall 0.020 vs 0.080 m (4.0x lower), "
            "corner 0.010 vs 0.050 m (5.0x lower).") in text
    assert "corner: front_turn 10 % of its scans" in text  # why: the PD's heuristic share there
    # where it is worse, by how much and why
    assert "  - minimum clearance: corner (0.700 m vs 0.850 m). Why: the PD turns away early" in text
    assert ("  - controller latency (mean): corner (2.000 ms vs 0.200 ms), hall (2.000 ms vs 0.200 ms). Why: a QP "
            "(linearisation + the QP solver) per scan against a closed-form law; p95 MPC 6.00 ms vs PD 0.50 ms") in text
    # law shares weighted by run length (both 10 s): MPC 95 % fresh solutions, 5 % shifted plans, on hall
    assert "MPC mpc 95 %, mpc_shifted 5 %; PD pd 95 %, front_turn 5 %" in text
    assert "The MPC answered 95.0 % of its scans with a fresh QP solution; the rest (mpc_shifted 5 %) mostly on hall 10 %" in text
    assert "- **Failed runs** (collision, timeout or a wrong safety stop): pd 0 of 2; mpc 0 of 2." in text
    # the MPC-vs-PD part comes before the per-metric list
    assert text.index("**MPC vs PD**") < text.index("Per metric over the 2 suite scenario(s)")


def test_the_verdict_on_the_grid_and_small_d_and_failures():
    grid = [run(metrics(f"grid_d{d:.2f}_v1.0", c, group="grid", desired_distance=d, mean_abs_error=e, **kw))
            for d, c, e, kw in ((0.25, "pd", 0.05, {}),
                                (0.25, "mpc", 0.09, {"failed": True, "safety_stops": 2, "completed": False,
                                                     "end_reason": "timeout", "safety_reasons": {"side": 7}}),
                                (1.0, "pd", 0.12, {}), (1.0, "mpc", 0.03, {}))]
    text = "\n".join(report.verdict(synthetic_suite() + grid, ["pd", "mpc"]))
    assert "- **Front-turn grid** (2 cells of d x v): failed cells pd 0; mpc 1 (d 0.25 v 1)." in text
    assert ("  MPC vs PD, mean |error|: MPC lower in 1 of 2 cells, higher in 1; median PD / MPC ratio 2.3; "
            "the MPC is worse at d 0.25 v 1 (0.090 vs 0.050 m).") in text
    assert ("  Small d (<= 0.5 m, 1 cells): MPC lower error in 0, higher in 1; failed: MPC 1, PD 0 (the MPC's: "
            "d 0.25 v 1: grid_d0.25_v1.0 (2 safety stop(s), zone side, timeout)).") in text
    assert "mpc 1 of 4: grid_d0.25_v1.0 (2 safety stop(s), zone side, timeout)" in text


def test_the_verdict_without_the_pd_or_with_one_controller():
    only = [r for r in synthetic_suite() if r["metrics"]["controller"] == "mpc"]
    text = "\n".join(report.verdict(only, ["mpc"]))
    assert "Only **mpc** ran" in text and "MPC vs PD" not in text
    crashed = synthetic_suite() + [run(metrics("corner", "pp", mean_abs_error=0.005)),
                                   run({"scenario": "hall", "controller": "pp", "group": "suite",
                                        "error": "RuntimeError: boom", "failed": True})]
    text = "\n".join(report.verdict(crashed, ["pd", "mpc", "pp"]))
    assert "pp 1 of 2: hall (crashed: RuntimeError: boom)" in text
    assert "Per metric over the 1 suite scenario(s) every controller ran" in text  # not hall: pp has no figures
    assert "- **mean |error|** (lower is better): **pp** wins (pp 0.005 m, mpc 0.010 m, pd 0.050 m" in text
    assert "**MPC vs PD** over 2 scenario(s)" in text  # the MPC and the PD both ran both


def grid_metrics() -> list[dict]:
    """The MPC's cells are 3-4x better than the PD's: on separate scales they would look the same."""
    out = []
    for d, e_pd, e_mpc in ((0.5, 0.20, 0.05), (1.0, 0.30, 0.08)):
        for v in (1.0, 2.0):
            out.append(metrics(f"grid_d{d:.2f}_v{v:.1f}", "pd", "grid", desired_distance=d, velocity=v,
                               mean_abs_error=e_pd * v))
            out.append(metrics(f"grid_d{d:.2f}_v{v:.1f}", "mpc", "grid", desired_distance=d, velocity=v,
                               mean_abs_error=e_mpc * v, failed=(d == 0.5 and v == 2.0)))
    return out


def test_grid_heat_maps_share_one_colour_scale():
    figs = report.grid_error_figures(grid_metrics(), plt)
    try:
        assert set(figs) == {"pd", "mpc"}
        assert report.grid_error_scale(grid_metrics()) == (0.0, pytest.approx(0.6))
        for fig in figs.values():
            (image,) = fig.axes[0].images
            assert image.get_clim() == (0.0, pytest.approx(0.6))  # the largest cell of either controller
            label = fig.axes[1].get_ylabel()  # the colour bar
            assert "one scale for pd, mpc" in label and "0 - 0.60 m" in label
        texts = [t.get_text() for t in figs["mpc"].axes[0].texts]
        assert "0.10\nFAIL" in texts and "0.05" in texts
    finally:
        for fig in figs.values():
            plt.close(fig)


def trace(xs, ys, stop_at=None) -> dict:
    n = len(xs)
    return {"t": [0.1 * k for k in range(n)], "x": list(xs), "y": list(ys), "error": [0.0] * n,
            "stop": [1 if stop_at is not None and k >= stop_at else 0 for k in range(n)]}


def legend_texts(ax) -> list[str]:
    return [t.get_text() for t in ax.get_legend().get_texts()]


def test_path_plot_legend_names_every_mark():
    sc = make_scenario("inside_corner")
    x0, y0 = sc.start[:2]
    runs = [run(metrics(sc.name, "pd"), trace([x0, x0 + 1, x0 + 2], [y0, y0, y0 + 0.5], stop_at=2)),
            run(metrics(sc.name, "mpc"), trace([x0, x0 + 1, x0 + 2], [y0, y0 + 0.1, y0 + 0.6]))]
    fig, ax = report.path_figure(sc, runs, plt)
    try:
        texts = legend_texts(ax)
        for entry in (report.LEGEND_WALLS, report.LEGEND_GATE, report.LEGEND_FINISH, report.LEGEND_START,
                      report.legend_stop("pd"), "pd path", "mpc path"):
            assert texts.count(entry) == 1, (entry, texts)
        assert report.legend_stop("mpc") not in texts  # no stop, no mark, no entry
    finally:
        plt.close(fig)
    people = make_scenario("obstacle")
    fig, ax = report.path_figure(people, [run(metrics(people.name, "pd"), trace([0, 1], [1, 1]))], plt)
    try:
        assert report.LEGEND_PERSON in legend_texts(ax)
    finally:
        plt.close(fig)


def test_path_plot_of_a_map_names_the_end_area():
    sc = make_scenario("stata")  # an occupancy map
    x0, y0 = sc.start[:2]
    sc = dataclasses.replace(sc, finish_area=(x0 + 4.0, y0, 1.0))  # an end area, as `--end x,y,r` gives
    fig, ax = report.path_figure(sc, [run(metrics(sc.name, "mpc"), trace([x0, x0 + 1], [y0, y0]))], plt)
    try:
        texts = legend_texts(ax)
        assert report.LEGEND_END_AREA in texts and report.LEGEND_CELLS in texts and report.LEGEND_START in texts
    finally:
        plt.close(fig)


def test_path_plots_have_the_worlds_aspect():
    sc = make_scenario("loop_right")  # 16 x 10 m
    fig, ax = report.path_figure(sc, [run(metrics(sc.name, "pd"), trace([4.0, 8.0], [1.0, 1.0]))], plt)
    try:
        (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
        assert x0 <= 0.0 and x1 >= 16.0 and y0 <= 0.0 and y1 >= 10.0  # the whole loop is drawn
        w, h = fig.get_size_inches()
        assert w / h == pytest.approx((x1 - x0) / (y1 - y0), rel=0.02)
    finally:
        plt.close(fig)
    long = make_scenario("straight")  # a 30 m wall
    fig, ax = report.path_figure(long, [run(metrics(long.name, "pd"), trace([0.0, 25.0], [1.0, 1.0]))], plt)
    try:
        w, h = fig.get_size_inches()
        assert w / h > 3.0
        assert report.figure_size(30.0, 3.0) == (9.0, 2.5) and report.figure_size(3.0, 30.0) == (2.5, 9.0)
    finally:
        plt.close(fig)


def png_size(path) -> tuple[int, int]:
    data = path.read_bytes()[:24]
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", data[16:24])


def test_write_plots_saves_every_label_unclipped(tmp_path):
    sc = make_scenario("inside_corner")
    x0, y0 = sc.start[:2]
    results = [run(metrics(sc.name, c), trace([x0, x0 + 1, x0 + 2], [y0, y0, y0 + 0.5], stop_at=2))
               for c in ("pd", "mpc")]
    results += [run(m) for m in grid_metrics()]
    report.write_plots(tmp_path, results, {sc.name: sc})
    plots = tmp_path / "plots"
    for name in ("path_inside_corner.png", "error_inside_corner.png", "grid_error_pd.png", "grid_error_mpc.png",
                 "grid_failures.png"):
        assert (plots / name).stat().st_size > 1000, name
    # saved with bbox_inches="tight": the image is the figure's tight box (legend outside the axes included),
    # not the figure's nominal size, which would cut the legend off
    fig, ax = report.path_figure(sc, results[:2], plt)
    try:
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        tight = fig.get_tightbbox(renderer)
        legend = ax.get_legend().get_window_extent(renderer).transformed(fig.dpi_scale_trans.inverted())
        assert tight.x0 <= legend.x0 + 1e-6 and legend.x1 <= tight.x1 + 1e-6
        assert legend.x1 > fig.get_size_inches()[0]  # the legend lies outside the nominal figure
        w, h = png_size(plots / "path_inside_corner.png")
        assert w == pytest.approx((tight.width + 0.2) * 110, rel=0.02)  # + savefig's 0.1 in padding a side
        assert h == pytest.approx((tight.height + 0.2) * 110, rel=0.02)
    finally:
        plt.close(fig)
