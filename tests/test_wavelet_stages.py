"""wavelet.* and transform.spherical-harmonics stages: sample -> analyze -> synthesize -> resample."""

from __future__ import annotations

import pickle
import types

import numpy as np
import pytest
from meshmark.flow.stage import STAGE_ATTR
from meshmark.plugins.mesh import Mesh
from meshmark.plugins.sample import stages as sample_stages
from meshmark.plugins.sphere import subdivided_sphere
from meshmark.plugins.wavelet import Coefficients, Transform
from meshmark.plugins.wavelet import stages as wavelet_stages

ANALYZE = {
    "linear": wavelet_stages.analyze_linear,
    "linear-lifting": wavelet_stages.analyze_linear_lifting,
    "butterfly": wavelet_stages.analyze_butterfly,
    "butterfly-lifting": wavelet_stages.analyze_butterfly_lifting,
}


@pytest.fixture(scope="module")
def sampling():
    h = subdivided_sphere("icosahedron", 3)
    S = np.array(h.vertices)
    V = S * (1 + 0.25 * np.sin(2 * S[:, [1]]))
    sphere = types.SimpleNamespace(mesh=Mesh(V, np.array(h.faces[3]), name="blob"), S=S)
    return sample_stages.sample(sphere, level=5)


def test_stage_registration():
    specs = {s.id: s for obj in vars(wavelet_stages).values() for s in getattr(obj, STAGE_ATTR, ())}
    assert set(specs) == {f"wavelet.analyze:{k}" for k in ANALYZE} | {
        "wavelet.synthesize:default",
        "transform.spherical-harmonics:default",
    }
    assert specs["wavelet.analyze:butterfly"].params["levels"].default == 3
    assert specs["transform.spherical-harmonics:default"].params["l_max"].default == 32


@pytest.mark.parametrize("scheme", sorted(ANALYZE))
def test_wavelet_pipeline_round_trip(sampling, scheme):
    coefficients = ANALYZE[scheme](sampling, levels=3)
    assert isinstance(coefficients, Coefficients)
    assert isinstance(coefficients.transform, Transform)
    assert coefficients.transform.name == scheme
    assert coefficients.values.shape == (sampling.n_samples, 3)
    assert coefficients.band("approximation").shape == (162, 3)
    signal = wavelet_stages.synthesize(coefficients)
    assert np.abs(signal.values - sampling.P).max() < 1e-12
    mesh = sample_stages.resample(signal)
    assert np.abs(mesh.V - sampling.V).max() < 1e-12
    # a modified coefficient moves the mesh, locally
    modified = coefficients.values.copy()
    modified[coefficients.bands[1].index][0] += 0.01  # level-2 detail: reaches level-3 vertices
    moved = sample_stages.resample(wavelet_stages.synthesize(coefficients.replace(modified)))
    displacement = np.linalg.norm(moved.V - sampling.V, axis=1)
    assert 0.005 < displacement.max() <= 0.02
    assert (displacement > 1e-12).mean() < 0.1
    blob = pickle.dumps(coefficients)
    again = pickle.loads(blob)
    assert np.array_equal(again.transform.synthesize(again.values), signal.values)


def test_spherical_harmonics_stage(sampling):
    coefficients = wavelet_stages.sh(sampling, l_max=8)
    assert coefficients.values.shape == (81, 3) and coefficients.transform.positions is None
    assert isinstance(coefficients.transform, Transform)
    assert [b.name for b in coefficients.bands][:2] == ["l=0", "l=1"]
    signal = wavelet_stages.synthesize(coefficients)
    error = np.linalg.norm(signal.values - sampling.P, axis=1)
    assert error.max() < 0.05  # a smooth blob is well approximated at degree 8
    assert signal.meta["transform"] == "spherical-harmonics"
    assert coefficients.transform.fit_rows == 642  # level 3: 4 * 81 <= 642
    full = wavelet_stages.sh(sampling, l_max=8, fit_level=5)
    assert full.transform.fit_rows == sampling.n_samples
    assert np.abs(full.values - coefficients.values).max() < 0.01  # the fit barely depends on the level
    with pytest.raises(ValueError, match="fit_level"):
        wavelet_stages.sh(sampling, l_max=8, fit_level=6)


def test_invalid_coefficient_values_raise(sampling):
    coefficients = ANALYZE["linear"](sampling)
    with pytest.raises(ValueError, match="shape"):
        coefficients.replace(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="values"):
        Coefficients(coefficients.transform, np.zeros(4), sampling)
    with pytest.raises(KeyError):
        coefficients.band("detail-99")
    with pytest.raises(ValueError, match="levels"):
        ANALYZE["butterfly"](sampling, levels=6)
