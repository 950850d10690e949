"""Kim flexible-joint plant: eq (1) from the physical parameters and eq (5) by exact ZOH."""

import numpy as np
import pytest

from servosynth.plants import KimParameters, kim_flexible_joint, zoh
from tests.support import example

# eq (1) as printed; 736 is the known misprint of 1/(n Jm) = 763.3 and is checked separately
EQ1_A = np.array([[0, 4.8, 0, 0], [-139, 0, 667, 0], [0, 0, 0, 1], [72.8, 0, -350, -61.3]])
EQ1_B = np.array([0, 0, 0, 21.7])
EQ5 = example("kim_flexible_joint")["paper"]["eq5"]
EQ5_PHI, EQ5_GAMMA = np.array(EQ5["Phi"]), np.array(EQ5["Gamma"])
MISPRINTED = np.zeros((4, 4), bool)
MISPRINTED[[0, 2, 3], 3] = True  # column 4 but its second entry (papers' README)


def _printed_precision(x):
    """Half a unit in the last printed digit of each entry (3 significant figures here)."""
    x = np.abs(np.asarray(x, float))
    with np.errstate(divide="ignore"):
        mag = np.where(x > 0, 10.0 ** (np.floor(np.log10(np.where(x > 0, x, 1))) - 2), 0.5)
    return 0.5 * mag + 1e-12


def test_eq1_from_physical_parameters():
    p = kim_flexible_joint()
    nonzero = EQ1_A != 0
    # printed to 3 significant figures (667 = 666.7, 139 = 138.9, 350 = 349.6)
    assert np.all(np.abs(p.A[nonzero] - EQ1_A[nonzero]) <= _printed_precision(EQ1_A[nonzero]))
    assert np.all(p.A[~nonzero] == 0)
    assert np.all(np.abs(p.B.ravel() - EQ1_B) <= _printed_precision(EQ1_B))
    load, motor = p.friction[1].column, p.friction[0].column
    assert load[1] == pytest.approx(3.33, abs=0.005)
    assert p.E_disturbance[1] == pytest.approx(3.33, abs=0.005)
    prm = KimParameters()
    assert motor[3] == pytest.approx(1 / (prm.n * prm.Jm))
    assert motor[3] == pytest.approx(763.3, abs=0.05)  # the paper prints 736


def test_eq5_by_exact_zoh():
    Phi, Gamma = kim_flexible_joint().discretize(0.05)
    ok = ~MISPRINTED
    assert np.all(np.abs(Phi[ok] - EQ5_PHI[ok]) <= 0.0015)
    assert np.all(np.abs(Phi[MISPRINTED] - EQ5_PHI[MISPRINTED]) > 0.1)
    assert np.all(np.abs(Gamma.ravel() - EQ5_GAMMA) <= 0.0015)
    # the misprinted column 4: the papers' README gives about 0.031, 0.014, -0.004
    assert Phi[[0, 2, 3], 3] == pytest.approx([0.031, 0.014, -0.004], abs=0.0015)


def test_zoh_matches_series_for_singular_A():
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([0.0, 1.0])
    Phi, Gamma = zoh(A, B, 0.1)
    assert np.allclose(Phi, [[1, 0.1], [0, 1]])
    assert np.allclose(Gamma.ravel(), [0.005, 0.1])
