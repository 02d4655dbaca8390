"""The adaptive estimator on the wires where its corrections diverged before the
observability gates and the projected bounds (issue 14: eps_L +3 % and rho_M +5 %, and on
the return-point default A_S/A_F -1.5 degC): a shortened P5-like run (10 s conditioning,
the first heating through the austenite window and the first 1 % plateau) stays bounded.
The divergences began within 5 s of the first transformation (sigma +250 MPa, T1 error
above 1000 K: eps_L +3 % on the old design)."""

from __future__ import annotations

import pytest
from sma_controller.experiments import protocols_robustness as rb

SHORT = dict(rb.NOMINAL_RUN, duration=40.0, delay=10.0, transient=20.0)


@pytest.mark.parametrize(("estimator", "case"), [
    ("adaptive", "eps_L+"), ("strain_dT", "rho_M+"), ("strain_dT", "A_S_A_F-")])
def test_no_divergence_where_the_corrections_diverged(estimator, case):
    """Bounded where the old design ran away. (h is still in its transient on this short
    run: 40 MPa errors there for the strain-only filter too, so only a runaway fails.)
    Still running away, reported in the README and not listed: R + eps_L on rho_M +5 %
    (full run), R + dT on rho_M +5 % (this short run: h error 1055)."""
    c = rb.grid_cases(1, estimator, [case], SHORT)[0]
    r = rb.run_one(c)
    assert abs(r["sigma_err"]["mean"]) < 25.0  # the eps_L bias alone is 15 MPa
    assert r["T1_err"]["max_abs"] < 15.0
    assert r["h_err"]["max_abs"] < 60.0
    for key, (lo, hi) in (("eps_L_correction_final", (-0.004, 0.004)),
                          ("dT_correction_final", (-5.0, 5.0))):
        if key in r:
            assert lo <= r[key] <= hi
