"""REKLAB's real human ankle records (reklab/reklab_public, stiffnessID/experimental_data.mat; GPL v2, so not
shipped: the tests skip unless the file is in $SPRINGLIKE_REKLAB, default /work/realdata/reklab).

What physiology and the record itself say, not numbers taken from springlike: an ankle's intrinsic stiffness
at these small mean torques lies between 20 and 300 N m/rad and the foot-plate inertia between 0.005 and
0.05 kg m^2; the reflex pathway must explain variance the intrinsic one cannot (Kearney et al. 1997: the
intrinsic-only model leaves 10-45 % of the torque unexplained in plantarflexed records); and with the torque
read with the other sign, K and I turn negative and the fit says which --force-sign to use.
"""

import os
import warnings
from pathlib import Path

import numpy as np
import pytest

from ident import fit_cascade, fit_dynamic
from protocols import DataWarning, read_recording

PATH = Path(os.environ.get("SPRINGLIKE_REKLAB", "/work/realdata/reklab")) / "experimental_data.mat"
pytestmark = pytest.mark.skipif(not PATH.is_file(), reason=f"{PATH} is absent: REKLAB's data are GPL v2 and not "
                                "shipped; set SPRINGLIKE_REKLAB to the folder holding experimental_data.mat")


def _read(name, **options):
    return read_recording(PATH, columns={"x": f"{name}:pos1", "fx": f"{name}:tq1"},
                          units={"position": "rad", "force": "N*m"}, **options)


def test_the_plantarflexed_record_needs_its_reflex_pathway():
    rec = _read("z_pf")
    assert rec.coordinates == "joint" and rec.rate == pytest.approx(1000.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error", DataWarning)  # no spike, no inverted sign, no other data warning
        fit = fit_cascade(rec, nonlinearity="rectify")
    K_i, I_ = fit.matrix("K_i")[0, 0], fit.matrix("M")[0, 0]
    assert 20.0 < K_i < 300.0 and 0.005 < I_ < 0.05, (K_i, I_)
    assert 0.02 <= fit.delay <= 0.09, fit.delay  # a stretch reflex's latency
    assert fit.vaf["total"] > fit.vaf["intrinsic_only"] + 10.0, fit.vaf


def test_the_other_force_sign_is_named():
    rec = _read("z_df2", force_sign=-1.0)
    with pytest.warns(DataWarning, match="--force-sign 1"):
        fit = fit_dynamic(rec)
    assert fit.K[0, 0] < 0 and fit.M[0, 0] < -5 * fit.M_se[0, 0]
    assert np.isfinite(fit.K).all()


def test_info_proposes_the_command_that_reads_the_ankle_right():
    """`info` names the joint's units in the fit command it proposes, and says the torque's sign is springlike's
    (measured: with --force-sign -1 the inertia is 42 SE below zero)."""
    from protocols.formats.describe import describe

    info = describe(PATH)
    assert "--units 'position=rad,force=N*m'" in info.fit_command
    assert any("has springlike's sign" in n for n in info.notes) and not any("(--force-sign -1)" in n for n in info.notes)
