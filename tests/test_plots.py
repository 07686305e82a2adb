"""The envelope decimation of time series for plots: the extremes of every pixel column kept."""

from __future__ import annotations

import numpy as np

from workbench.plots import envelope


def test_an_envelope_keeps_each_columns_extremes_in_order_and_a_single_spike():
    rng = np.random.default_rng(0)
    t = np.linspace(0.0, 30.0, 30001)
    y = np.sin(t) + 0.01 * rng.standard_normal(t.size)
    y[12345] = 7.0  # one sample: a stride of 25 would very likely drop it
    te, ye = envelope(t, y, columns=1000)
    assert te.size <= 2 * 1000 + 2 and ye.max() == 7.0 and te[np.argmax(ye)] == t[12345]
    assert te[0] == t[0] and te[-1] == t[-1] and np.all(np.diff(te) >= 0)  # a time series still
    k = 31  # ceil(30001 / 1000) samples a column: the min and max of each, by a loop
    for c in range(0, t.size // k):
        part = y[c * k : (c + 1) * k]
        kept = ye[(te >= t[c * k]) & (te <= t[min(t.size - 1, (c + 1) * k - 1)])]
        assert kept.min() == part.min() and kept.max() == part.max()


def test_an_envelope_of_several_series_and_of_a_short_one():
    t = np.arange(5000.0)
    Y = np.column_stack([np.sin(t / 100), -np.cos(t / 70)])
    te, ye = envelope(t, Y, columns=100)
    assert te.shape == ye.shape == (202, 2)
    for j in range(2):
        assert ye[:, j].max() == Y[:, j].max() and ye[:, j].min() == Y[:, j].min()
        np.testing.assert_array_equal(ye[:, j], Y[te[:, j].astype(int), j])  # samples of the series, not new values
    short, ys = envelope(t[:150], Y[:150], columns=100)
    assert short.size == 150 and ys is not None and ys.shape == (150, 2)


def test_each_adapted_parameter_has_its_own_line_style_and_unit(scara, tmp_path, monkeypatch):
    """Twenty adapted parameters (the SCARA's pi): twenty lines, no two of the same colour and
    style, each label carrying the parameter's unit (kg, kg m, kg m^2 by its name)."""
    from types import SimpleNamespace

    from workbench.stages import control_plots

    names = list(scara.pi_names)
    t = np.linspace(0.0, 3.0, 301)
    log = SimpleNamespace(t=t, xc_names=tuple(names), xc=scara.pi + np.outer(t, np.linspace(0.1, 2.0, len(names))))
    law = SimpleNamespace(logged=lambda robot: names)
    figures = []
    monkeypatch.setattr(control_plots, "save", lambda fig, out, tight=False: figures.append(fig))
    control_plots.adaptation(scara, law, log, tmp_path / "adaptation.png")
    lines = figures[0].axes[0].get_lines()
    assert len(lines) == len(names) == 20
    assert len({(line.get_color(), line.get_linestyle()) for line in lines}) == 20
    units = {"m_l1": "[kg]", "m_l1*l1": "[kg m]", "I_m3": "[kg m^2]"}
    for line in lines:
        name = line.get_label().split(" [")[0]
        if name in units:
            assert units[name] in line.get_label()
    assert "unit" in figures[0].axes[0].get_ylabel()
