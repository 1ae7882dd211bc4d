"""Figures a reviewer accepts: speed axes from zero, file names with the unit shown,
Wilson intervals and the named spread in report.md."""

import re

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.container import ErrorbarContainer

from kilotwin.analysis import stats as stats_mod
from kilotwin.cli import main
from kilotwin.experiments.reproduce import figures


@pytest.fixture
def captured(monkeypatch):
    """Every figure saved, by file name, with its Matplotlib figure."""
    figs = {}
    save = figures._save

    def keep(fig, out_dir, name, caption):
        figs[name] = fig
        return save(fig, out_dir, name, caption)

    monkeypatch.setattr(figures, "_save", keep)
    return figs


def _axis_unit(label: str) -> str:
    return re.search(r"\(([^)]*)\)\s*$", label)[1]


def test_straight_and_circle_figures_start_speed_at_zero_and_name_their_unit(captured, tmp_path):
    common = ["--trials", "2", "--duration", "6", "--workers", "0", "--quiet"]
    assert (
        main(["reproduce", "straight", "--sizes", "2", *common, "--out", str(tmp_path / "s")]) == 0
    )
    assert main(["reproduce", "circle", "--sizes", "2", *common, "--out", str(tmp_path / "c")]) == 0
    units = {"cm/s": "cm_per_s", "cm": "cm", "deg": "deg"}
    for name in (
        "straight_speed_cm_per_s",
        "straight_net_speed_success_cm_per_s",
        "straight_lateral_deviation_cm",
        "straight_distortion_deg",
        "circle_speed_cm_per_s",
    ):
        ax = captured[name].axes[0]
        assert name.endswith(units[_axis_unit(ax.get_ylabel())]), (name, ax.get_ylabel())
        assert ax.get_ylim()[0] == 0.0, name
        assert (
            tmp_path / ("s" if name.startswith("s") else "c") / "figures" / f"{name}.png"
        ).is_file()


def test_report_gives_wilson_intervals_and_names_the_spread(tmp_path):
    out = tmp_path / "s"
    argv = ["reproduce", "straight", "--sizes", "1", "--trials", "3", "--duration", "5"]
    assert main([*argv, "--workers", "0", "--quiet", "--out", str(out)]) == 0
    report = (out / "report.md").read_text()
    assert "mean ± 1 s.d." in report
    # 0 of 3 in 5 s: the Wilson interval of 0/3 is 0-56 %
    assert "0 (0 %, 95 % CI 0-56 %)" in report


def test_the_tuning_history_has_whole_trial_ticks(monkeypatch, tmp_path):
    optuna = pytest.importorskip("optuna")
    from kilotwin.experiments.tuning import report
    from kilotwin.twin import figure

    saved = {}
    real = figure.save
    monkeypatch.setattr(
        figure,
        "save",
        lambda fig, path, **kw: saved.setdefault("fig", fig) and real(fig, path, **kw),
    )
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study()
    for k in range(3):
        trial = study.ask()
        for key in ("loss", *report.OBJECTIVES):
            trial.set_user_attr(key, 1.0 / (k + 1))
        study.tell(trial, 1.0 / (k + 1))
    report.plot_history(study, tmp_path / "history.png")
    ticks = saved["fig"].axes[-1].get_xticks()
    assert len(ticks) and all(float(t).is_integer() for t in ticks)


# Figures as a scientist expects (issue 30.4), read from the matplotlib artists.

SPEEDS = {"1x1": [1.0, 1.4, 1.1], "2x2": [0.8, 0.9, 1.3, 1.0]}  # cm/s, all successes
DEVIATIONS = {"1x1": [2.0, 3.5, 1.0], "2x2": [4.0, 1.0, 2.5, 3.0]}  # cm


def _records():
    out = []
    for size, speeds in SPEEDS.items():
        rows = int(size[0])
        for k, (v, d) in enumerate(zip(speeds, DEVIATIONS[size], strict=True)):
            out.append(
                {
                    "key": f"straight-{size}-{k:03d}",
                    "experiment": "straight",
                    "variant": "",
                    "size": size,
                    "rows": rows,
                    "cols": rows,
                    "success": True,
                    "status": "success",
                    "speed_m_s": v / 100,
                    "net_speed_m_s": v / 100,
                    "lateral_deviation_m": d / 100,
                    "distortion_deg": 2.0 + k,
                }
            )
    return out


def _load(_key):
    t = np.linspace(0.0, 60.0, 61)
    dx, dy = np.array([0.0, 0.045, 0.0, 0.045]), np.array([0.0, 0.0, 0.045, 0.045])
    x = 0.4 + 0.01 * t[:, None] + dx  # a 2 x 2 robot moving along y = 1 m
    return {"t_s": t, "x_m": x, "y_m": 1.0 + dy + 0.0 * x}


@pytest.fixture
def straight(captured, tmp_path):
    files = figures.straight_figures(tmp_path, _records(), _load)
    return {f.name: f for f in files}, captured


def _error_bars(ax):
    """(x, half-width) of every vertical error bar of ``ax``, from its containers."""
    out = []
    for c in ax.containers:
        if isinstance(c, ErrorbarContainer) and c.lines[2]:
            for seg in c.lines[2][0].get_segments():
                if len(seg):
                    out.append((seg[0][0], 0.5 * abs(seg[1][1] - seg[0][1])))
    return out


@pytest.mark.parametrize(
    "name,values",
    [("straight_speed_cm_per_s", SPEEDS), ("straight_lateral_deviation_cm", DEVIATIONS)],
)
def test_by_size_plots_have_95_percent_t_intervals_said_in_the_caption(straight, name, values):
    files, figs = straight
    bars = _error_bars(figs[name].axes[0])
    assert len(bars) == 2  # one per size
    for (_, half), vals in zip(sorted(bars), values.values(), strict=True):
        v = np.array(vals)
        expected = stats_mod.t975(len(v) - 1) * v.std(ddof=1) / np.sqrt(len(v))
        assert half == pytest.approx(expected, rel=1e-9)
    assert "95 % t-interval" in files[name].caption
    assert "95 % CI" in [t.get_text() for t in figs[name].axes[0].get_legend().get_texts()]


def _legend_markers(fig):
    return {
        h.get_marker()
        for ax in fig.axes
        if ax.get_legend() is not None
        for h in ax.get_legend().legend_handles
        if hasattr(h, "get_marker") and h.get_marker() not in (None, "None", "")
    }


def _markers(fig):
    """The markers drawn (error bar caps are the error bar's, named as one in a legend)."""
    caps = {
        id(line)
        for ax in fig.axes
        for c in ax.containers
        if isinstance(c, ErrorbarContainer)
        for line in c.lines[1]
    }
    return {
        line.get_marker()
        for ax in fig.axes
        for line in ax.get_lines()
        if line.get_marker() not in (None, "None", "")
        and len(line.get_xdata())
        and id(line) not in caps
    }


def test_every_marker_is_in_a_legend_and_titles_stay_inside_the_frame(straight):
    _, figs = straight
    assert figs
    for name, fig in figs.items():
        assert _markers(fig) <= _legend_markers(fig), name
        FigureCanvasAgg(fig).draw()  # as saved: laid out, drawn
        renderer = fig.canvas.get_renderer()
        box = fig.bbox
        for ax in fig.axes:
            title = ax.title
            if title.get_text():
                ext = title.get_window_extent(renderer)
                assert box.x0 <= ext.x0 and ext.x1 <= box.x1 and ext.y1 <= box.y1, name
    texts = [t.get_text() for t in figs["straight_paths"].axes[0].get_legend().get_texts()]
    assert "target point" in texts


def test_one_colour_per_meaning_in_figures_trajectory_png_and_viewer(
    straight, monkeypatch, tmp_path
):
    from matplotlib.colors import to_rgb

    from kilotwin.twin import figure, plot
    from kilotwin.twin.scenario import builtin

    _, figs = straight
    ax = figs["straight_paths"].axes[0]
    target = [ln for ln in ax.get_lines() if ln.get_marker() == "+" and len(ln.get_xdata())]
    assert to_rgb(target[0].get_color()) == figure.REFERENCE_RGB
    kept = {}
    monkeypatch.setattr(plot, "save", lambda fig, path: kept.setdefault("fig", fig))
    for name in ("straight", "circle"):
        kept.clear()
        plot.plot_trial(_load(""), builtin(name, 1, 2), tmp_path / "t.png")
        ax = kept["fig"].axes[0]
        colours = {
            t.get_text(): h
            for h, t in zip(
                ax.get_legend().legend_handles, ax.get_legend().get_texts(), strict=True
            )
        }
        assert to_rgb(colours["CoM"].get_color()) == figure.COM_RGB
        if name == "straight":
            assert to_rgb(colours["finish line"].get_color()) == figure.FINISH_RGB
            assert to_rgb(colours["target point"].get_color()) == figure.REFERENCE_RGB
        else:
            assert to_rgb(colours["reference path"].get_edgecolor()) == figure.REFERENCE_RGB
        assert _markers(kept["fig"]) <= _legend_markers(kept["fig"])


def _sweep(variants):
    recs = []
    for k, v in enumerate(variants):
        for j in range(3):
            recs.append(
                {
                    "key": f"s-{k}-{j}", "experiment": "straight", "variant": v, "size": "2x2",
                    "rows": 2, "cols": 2, "success": j > 0, "status": "timeout",
                    "speed_m_s": 0.01 * (1 + j + k),
                }
            )  # fmt: skip
    return recs


def test_a_numeric_sweep_key_gets_a_numeric_axis(captured, tmp_path):
    figures.sweep_figures(tmp_path, _sweep(["k=0.3", "k=1", "k=3", "k=30"]), _load)
    rate_ax, speed_ax = captured["sweep_success_percent_speed_cm_per_s"].axes[:2]
    assert rate_ax.get_xscale() == "log"  # 0.3 to 30: a factor of 100
    np.testing.assert_allclose(rate_ax.get_xticks(), [0.3, 1, 3, 30])
    x_of_rates = sorted(c.lines[0].get_xdata()[0] for c in rate_ax.containers)
    np.testing.assert_allclose(x_of_rates, [0.3, 1, 3, 30])
    assert len(_error_bars(speed_ax)) == 4
    figures.sweep_figures(tmp_path, _sweep(["k=1", "k=2", "k=4"]), _load)
    rate_ax = captured["sweep_success_percent_speed_cm_per_s"].axes[0]
    assert rate_ax.get_xscale() == "linear"
    np.testing.assert_allclose(rate_ax.get_xticks(), [1, 2, 4])  # spaced by value
    figures.sweep_figures(tmp_path, _sweep(["mode=a", "mode=b"]), _load)
    rate_ax = captured["sweep_success_percent_speed_cm_per_s"].axes[0]
    np.testing.assert_allclose(rate_ax.get_xticks(), [0, 1])  # categories
    assert [t.get_text() for t in rate_ax.get_xticklabels()] == ["a", "b"]


def test_figure_counts_read_as_english():
    assert figures.figure_count(1) == "1 figure"
    assert figures.figure_count(0) == "0 figures" and figures.figure_count(7) == "7 figures"


def _variant_records(experiment, variants, size="2x2"):
    recs = []
    for v in variants:
        for j in range(3):
            recs.append(
                {
                    "key": f"{experiment}-{size}-{v}-{j:03d}", "experiment": experiment,
                    "variant": v, "size": size, "rows": 2, "cols": 2, "success": j > 0,
                    "status": "success" if j > 0 else "timeout", "speed_m_s": 0.01 * (1 + j),
                    "net_speed_m_s": 0.01, "lateral_deviation_m": 0.02 * j,
                    "distortion_deg": 3.0 + j,
                }
            )  # fmt: skip
    return recs


@pytest.mark.parametrize(
    "experiment,variants",
    [
        ("circle", [""]),
        ("deform", [""]),
        ("faults", ["rule-m0", "rule-m1", "rule-i1", "rule-leaderless-m1"]),
        ("stiffness", ["k0.2", "k2", "weld"]),
    ],
)
def test_each_figure_names_its_markers_and_keeps_its_titles_inside(
    captured, tmp_path, experiment, variants
):
    figures.FIGURES[experiment](tmp_path, _variant_records(experiment, variants), _load)
    assert captured
    for name, fig in captured.items():
        assert _markers(fig) <= _legend_markers(fig), name
        FigureCanvasAgg(fig).draw()
        renderer = fig.canvas.get_renderer()
        titles = [ax.title for ax in fig.axes] + [fig._suptitle]
        for title in titles:
            if title is not None and title.get_text():
                ext = title.get_window_extent(renderer)
                assert fig.bbox.x0 <= ext.x0 and ext.x1 <= fig.bbox.x1, (name, title.get_text())
                assert ext.y1 <= fig.bbox.y1, (name, title.get_text())


def test_a_file_sweep_says_1_figure_and_draws_its_key_on_a_numeric_axis(captured, tmp_path, capsys):
    soft = tmp_path / "soft.toml"
    soft.write_text(
        'base = "straight"\nname = "soft"\nduration_s = 2\n[lattice]\nrows = 2\ncols = 2\n'
    )
    argv = ["reproduce", str(soft), "--trials", "1", "--set", "lattice.stiffness_n_per_m=0.2,2"]
    assert main([*argv, "--workers", "0", "--out", str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    assert ", 1 figure in " in out, out
    rate_ax = captured["sweep_success_percent_speed_cm_per_s"].axes[0]
    np.testing.assert_allclose(rate_ax.get_xticks(), [0.2, 2.0])
    assert rate_ax.get_xlabel() == "lattice.stiffness_n_per_m"
