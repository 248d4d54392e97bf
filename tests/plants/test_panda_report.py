"""Prints how close the generated model is to the published numbers (run with ``pytest -s``)."""

import numpy as np

from dnnism_drake.plants.panda import parameters as P
from dnnism_drake.plants.panda.report import eigen_table, fk_error, format_report


def test_model_report_matches_published_eigenvalues():
    print("\n" + format_report())
    for r in eigen_table():
        assert np.isclose(r["lam_min"], r["pub_min"], rtol=2e-3, atol=1e-5), r
        assert np.isclose(r["lam_max"], r["pub_max"], rtol=2e-3), r
        if r["rotor"]:
            # With the rotor term, eig(M^-1) stays below 1/0.2055 + a little (wrist rotors).
            assert r["inv_max"] < 1.0 / P.REFLECTED_INERTIA.min()
    assert fk_error(num=20) < 1e-9
