"""Tests of sma_plant.identify: curve reading, quasi-static kinetics, fitting (issue 8).

Acceptance (issue 8):
1. from curves the model itself generates at 100-300 MPa with noise, the fit recovers the
   transformation temperatures within 0.5 degC and C_A, C_M within 5 %;
2. on the five real Flexinol curves (../shared/data/flexinol next to the repository) the
   RMS strain residual is below 0.002 for each curve and M_F < M_S, A_S < A_F.
The fits here are shortened (subsampled curves, few starts, capped evaluations) to keep
the file at a few seconds; the criteria are asserted on all points of every curve.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sma_plant import identify as idf
from sma_plant.model import Actuator, Parameters

REPO = Path(__file__).resolve().parents[3]
FLEXINOL = REPO.parent / "shared" / "data" / "flexinol"
TEMPERATURES = ("A_S", "A_F", "M_S", "M_F")


def _flexinol_files() -> list[Path]:
    files = sorted(FLEXINOL.glob("strain_temperature_*MPa.txt")) if FLEXINOL.is_dir() else []
    if not files:
        pytest.skip(f"real Flexinol curves not found at {FLEXINOL} (the shared data folder "
                    "next to the repository root)")
    return files


# ---------------------------------------------------------------------------------------
# Reading curves


def test_read_flexinol_format_and_median_stress():
    files = _flexinol_files()
    c = idf.read_curve(files[0])
    assert c.temperature.size == c.strain.size == c.stress_log.size > 400
    assert c.stress == pytest.approx(float(np.median(c.stress_log)))
    assert 0.0 <= c.strain.min() and c.strain.max() < 0.06  # a fraction, from the hot length
    k = c.i_max
    assert 0 < k < c.temperature.size - 1
    assert c.temperature[k] == c.temperature.max() > 130.0


def test_read_csv_with_time_sorts_rows(tmp_path):
    T = np.array([30.0, 50.0, 80.0, 100.0, 80.0, 50.0, 30.0])
    e = np.array([0.04, 0.039, 0.02, 0.0, 0.01, 0.035, 0.04])
    s = np.array([99.0, 101.0, 100.0, 100.5, 99.5, 100.0, 300.0])  # one outlier: median
    order = [3, 0, 6, 1, 5, 2, 4]
    path = tmp_path / "curve.csv"
    with open(path, "w") as fh:
        fh.write("time,Temperature [degC],strain,stress_MPa\n")
        for i in order:
            fh.write(f"{i * 0.5},{T[i]},{e[i]},{s[i]}\n")
    c = idf.read_curve(path)
    np.testing.assert_allclose(c.temperature, T)
    np.testing.assert_allclose(c.strain, e)
    np.testing.assert_allclose(c.time, np.arange(7) * 0.5)
    assert c.stress == pytest.approx(100.0)
    assert c.i_max == 3
    assert c.heating.sum() == 4


def test_read_rejects_percent_strain_and_missing_columns(tmp_path):
    bad = tmp_path / "pct.txt"
    bad.write_text("Temperature Strain Stress\n30 4.0 100\n60 3.0 100\n90 1.0 100\n60 2 100\n")
    with pytest.raises(ValueError, match="fraction"):
        idf.read_curve(bad)
    missing = tmp_path / "missing.csv"
    missing.write_text("temperature,strain\n30,0.04\n")
    with pytest.raises(ValueError, match="stress"):
        idf.read_curve(missing)


# ---------------------------------------------------------------------------------------
# Quasi-static kinetics


@pytest.mark.parametrize("memory", ["return_point", "zone_entry"])
@pytest.mark.parametrize("sigma", [100.0, 200.0])
def test_quasi_static_matches_slow_actuator(sigma, memory):
    """The stepper reproduces the plant (Actuator, model.py) along the plant's own T1 path:
    only the zone-entry point differs (one 5 ms step in the plant, exact here). On both
    memory rules of MODEL.md 6: on a monotone cycle they are the same model, which is why
    the identification has no memory option."""
    p = Parameters.thesis()
    a = Actuator(p, sigma=sigma, h=15.0, noise=False, memory=memory)
    T, E = [], []
    for k in range(int(280 / 0.01)):
        s = a.step(0.8 if k * 0.01 < 100.0 else 0.0, 0.01)
        if k % 10 == 0:
            T.append(s.T1)
            E.append(s.strain)
    T, E = np.array(T), np.array(E)
    k = int(np.argmax(T))
    assert T[k] > p.austenite_window(sigma)[1] and T[-1] < p.M_S  # full cycle
    eh, ec = idf.simulate_branches(p, sigma, T[: k + 1], T[k + 1:], start="rest")
    sim = np.concatenate([eh, ec])
    assert np.max(np.abs(sim - E)) < 2e-4
    assert np.ptp(E) > 0.03  # the comparison covers the transformations


def test_zone_edges_make_strain_continuous_in_thresholds():
    """Exact zone entry: moving A_S or M_S by a tiny amount moves the strain by a tiny
    amount (no jumps from a sampled entry point), so finite differences are usable."""
    p = Parameters.thesis()
    curve = idf.synthesize_curves(p, [100.0], noise_std=0.0, n_points=60)[0]
    base = idf.simulate_curve(p, curve)
    for name in ("A_S", "M_S", "sigma_S_cr"):
        for h in (1e-6, 1e-3):
            q = Parameters.from_dict({name: getattr(p, name) + h}, p)
            d = np.max(np.abs(idf.simulate_curve(q, curve) - base))
            assert d < 0.05 * h, (name, h, d)


def test_zone_edges_are_the_fine_grid_limit():
    """Inserting the zone edges equals stepping on a very fine grid (the plant's limit)."""
    p = Parameters.thesis()
    sigma = 120.0
    up = np.linspace(25.0, 95.0, 40)
    down = np.linspace(95.0, 25.0, 40)[1:]
    eh, ec = idf.simulate_branches(p, sigma, up, down, start="rest")
    fine_up = np.linspace(25.0, 95.0, 70001)
    fine_down = fine_up[::-1][1:]
    w = idf.KineticsStepper(p, 25.0, sigma)
    fh = w.sweep(fine_up, 1.0)
    fc = w.sweep(fine_down, -1.0)
    np.testing.assert_allclose(eh, np.interp(up, fine_up, fh), atol=2e-5)
    np.testing.assert_allclose(ec, np.interp(down, fine_down[::-1], fc[::-1]), atol=2e-5)


def test_cycled_start_closes_the_loop():
    """With the cycled start the measured heating begins where a cooling left the wire:
    the strain at the end of the cooling equals that at the start of the heating."""
    p = Parameters.thesis()
    for sigma in (60.0, 100.0, 200.0):
        T = np.concatenate([np.linspace(20.0, 110.0, 50), np.linspace(110.0, 20.0, 50)[1:]])
        eh, ec = idf.simulate_branches(p, sigma, T[:50], T[50:], start="cycled")
        assert ec[-1] == pytest.approx(eh[0], abs=1e-12)
        assert eh[0] - eh[-1] > 0.02  # it transforms


# ---------------------------------------------------------------------------------------
# Coordinates: order by construction


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0.0, 1.0), min_size=12, max_size=12))
def test_coordinates_keep_bounds_and_order(z):
    c = idf._Coordinates(idf.DEFAULT_FIT, idf.DEFAULT_BOUNDS, Parameters.thesis())
    v = c.to_values(np.array(z))
    for n in idf.DEFAULT_FIT:
        lo, hi = idf.DEFAULT_BOUNDS[n]
        assert lo - 1e-9 <= v[n] <= hi + 1e-9, n
    assert v["A_S"] < v["A_F"] and v["M_F"] < v["M_S"]
    assert v["sigma_S_cr"] < v["sigma_F_cr"] and v["D_M"] < v["D_A"]
    Parameters.from_dict(v)  # valid parameters
    zi = np.clip(np.array(z), 1e-3, 1 - 1e-3)  # round trip away from the clip at 1e-6
    np.testing.assert_allclose(c.to_z(c.to_values(zi)), zi, atol=1e-9)


def test_single_pair_member_respects_held_partner():
    base = Parameters.thesis()
    c = idf._Coordinates(["A_S", "M_S"], idf.DEFAULT_BOUNDS, base)
    for z in ([1.0, 0.0], [1.0, 1.0], [0.0, 0.0]):
        v = c.to_values(np.array(z))
        assert v["A_S"] < base.A_F and v["M_S"] > base.M_F


# ---------------------------------------------------------------------------------------
# Acceptance 1: recovery from synthetic curves


def test_fit_recovers_synthetic_parameters():
    truth = Parameters.thesis()
    curves = idf.synthesize_curves(truth, [100.0, 150.0, 200.0, 250.0, 300.0],
                                   noise_std=1e-4, seed=3, n_points=150,
                                   temperature_noise=0.05, offset_std=2e-3)
    # start far from the truth: the DSC set (Table 1) as base, the shape guess
    res = idf.fit(curves, base=Parameters.dsc(), max_points=100, n_starts=2,
                  explore_nfev=10, max_nfev=80, progress=None)
    for n in TEMPERATURES:
        assert abs(res.fitted[n] - getattr(truth, n)) < 0.5, (n, res.fitted[n])
    for n in ("C_A", "C_M"):
        assert abs(res.fitted[n] / getattr(truth, n) - 1.0) < 0.05, (n, res.fitted[n])
    assert abs(res.fitted["eps_L"] / truth.eps_L - 1.0) < 0.05
    for c in res.curves:
        assert c.rms_strain < 2e-4  # the noise level, 1e-4, plus the temperature noise
    # the per-curve offset absorbs the hot-length reference
    assert len({round(c.offset, 4) for c in res.curves}) > 1


# ---------------------------------------------------------------------------------------
# Acceptance 2: the real Flexinol curves


@pytest.fixture(scope="module")
def flexinol_fit():
    curves = [idf.read_curve(f) for f in _flexinol_files()]
    res = idf.fit(curves, max_points=100, n_starts=2, explore_nfev=10, max_nfev=60,
                  progress=None)
    return curves, res


def test_flexinol_fit_residuals_and_order(flexinol_fit):
    curves, res = flexinol_fit
    assert len(res.curves) == 5
    assert sorted(round(c.stress) for c in res.curves) == [50, 100, 150, 172, 200]
    for c, cur in zip(res.curves, curves, strict=True):
        assert c.n_points == cur.temperature.size  # RMS over every measured point
        assert c.rms_strain < 0.002, (c.name, c.rms_strain)
    f = res.fitted
    assert f["M_F"] < f["M_S"] and f["A_S"] < f["A_F"]
    assert res.params.M_F < res.params.M_S and res.params.A_S < res.params.A_F
    # a different wire from the thesis's: its austenite finishes far above NiTiCu's 56.6
    assert res.params.austenite_window(100.0)[1] > 90.0
    assert 3.0 < f["C_A"] < 20.0 and 3.0 < f["C_M"] < 20.0


def test_outputs_load_as_ros_parameter_file(flexinol_fit, tmp_path):
    import yaml

    curves, res = flexinol_fit
    paths = idf.write_outputs(res, curves, tmp_path / "out")
    p = Parameters.from_yaml(paths["params"])
    for n in res.names:
        assert getattr(p, n) == pytest.approx(res.fitted[n])
    doc = yaml.safe_load(paths["params"].read_text())
    (node,) = doc.values()
    assert set(node["ros__parameters"]["model"]) == set(Parameters.field_names())
    fj = json.loads(paths["fit"].read_text())
    assert set(fj["fitted"]) == set(res.names)
    for k in ("bounds", "initial", "cost", "curves"):
        assert k in fj
    for c in fj["curves"]:
        assert {"file", "stress", "offset", "rms_strain", "n_points"} <= set(c)
        assert math.isfinite(c["rms_strain"])
    assert paths["overlay"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# ---------------------------------------------------------------------------------------
# Command line


def test_command_line_on_written_curves(tmp_path, capsys):
    truth = Parameters.thesis()
    curves = idf.synthesize_curves(truth, [120.0, 200.0, 280.0], noise_std=5e-5, seed=1,
                                   n_points=60)
    files = []
    for i, c in enumerate(curves):
        path = tmp_path / (f"c{i}.csv" if i % 2 else f"c{i}.txt")
        with open(path, "w") as fh:
            if i % 2:
                fh.write("temperature,strain,stress\n")
                for row in zip(c.temperature, c.strain, c.stress_log, strict=True):
                    fh.write(",".join(f"{x:.10g}" for x in row) + "\n")
            else:
                fh.write("Temperature Strain Stress\n")
                for row in zip(c.temperature, c.strain, c.stress_log, strict=True):
                    fh.write(" ".join(f"{x:.10g}" for x in row) + "\n")
        files.append(str(path))
    out = tmp_path / "fit"
    rc = idf.main([*files, "--out", str(out), "--starts", "1", "--max-nfev", "40",
                   "--fit", "A_S,A_F,C_A,M_S,M_F,C_M", "--fix", "eps_L=0.03953",
                   "--no-plot"])
    assert rc == 0
    captured = capsys.readouterr()
    assert "iteration" in captured.err or "polish" in captured.err  # progress shown
    assert "rms strain" in captured.out
    fj = json.loads((out / "fit.json").read_text())
    assert set(fj["fitted"]) == {"A_S", "A_F", "C_A", "M_S", "M_F", "C_M"}
    assert abs(fj["fitted"]["A_S"] - truth.A_S) < 0.5
    assert Parameters.from_yaml(out / "params.yaml").eps_L == pytest.approx(0.03953)


def test_sweep_equals_repeated_step():
    p = Parameters.thesis()
    for sigma in (20.0, 100.0, 200.0):
        path = np.concatenate([np.linspace(22.0, 100.0, 157), np.linspace(100.0, 22.0, 157)])
        a = idf.KineticsStepper(p, 22.0, sigma)
        b = idf.KineticsStepper(p, 22.0, sigma)
        sa = np.concatenate([a.sweep(path[:157], 1.0), a.sweep(path[157:], -1.0)])
        sb = [b.step(float(T), None, 1.0 if k < 157 else -1.0, 0.0) if T != b.T1
              else b.strain() for k, T in enumerate(path)]
        np.testing.assert_allclose(sa, sb, rtol=0, atol=1e-15)
        assert (a.zone, a.xi_s, a.xi_t) == (b.zone, b.xi_s, b.xi_t)
