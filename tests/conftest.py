"""Shared fixtures: small closed-form meshes and the optional ../shared/models folder."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT.parent / "shared" / "models"
REAL = MODELS / "real"


@pytest.fixture(scope="session")
def models_dir() -> Path:
    """The folder of shared test meshes; tests using it skip when it is absent."""
    if not MODELS.is_dir():
        pytest.skip(f"test meshes not found at {MODELS} (optional; see tests/README)")
    return MODELS


def shared_model(name: str) -> Path:
    """Path of one shared model, skipping the test when it is absent."""
    p = MODELS / name
    if not p.exists():
        pytest.skip(f"test mesh {name} not found in {MODELS}")
    return p


def real_model(name: str) -> Path:
    """Path of one real-world file of ``../shared/models/real``, skipping the test when it is absent."""
    p = REAL / name
    if not p.exists():
        pytest.skip(f"real-world file {name} not found in {REAL}")
    return p


# -- CI must not skip silently: when ../shared/models is there, a test that skips for want of a model fails
# the run (a renamed or missing file would otherwise turn a model test into a silent skip).
# MESHMARK_ALLOW_MODEL_SKIPS=1 lifts this for a partial local copy of the folder.
_model_skips: list[tuple[str, str]] = []


def _skip_reason(report) -> str:
    longrepr = report.longrepr
    return str(longrepr[-1]) if isinstance(longrepr, tuple) else str(longrepr)


def pytest_runtest_logreport(report):
    if report.skipped and MODELS.is_dir():
        reason = _skip_reason(report)
        if str(MODELS) in reason:
            _model_skips.append((report.nodeid, reason))


def pytest_terminal_summary(terminalreporter):
    if _model_skips and os.environ.get("MESHMARK_ALLOW_MODEL_SKIPS") != "1":
        terminalreporter.section("model tests skipped although ../shared/models is present", red=True)
        for nodeid, reason in _model_skips:
            terminalreporter.line(f"{nodeid}: {reason}")


def pytest_sessionfinish(session, exitstatus):
    if _model_skips and exitstatus == 0 and os.environ.get("MESHMARK_ALLOW_MODEL_SKIPS") != "1":
        session.exitstatus = 1


@pytest.fixture
def tetrahedron():
    V = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], dtype=float) / np.sqrt(3)
    F = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]], dtype=np.int64)
    return V, F


@pytest.fixture
def octahedron():
    V = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=float)
    F = np.array(
        [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]],
        dtype=np.int64,
    )
    return V, F


def star_mesh(seed=0, levels=3):
    """A star-shaped, asymmetric closed mesh: a subdivided octahedron pushed out by seeded bumps."""
    from meshmark.plugins.attack.connectivity import midpoint_subdivide

    V = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=float)
    F = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])
    V, F = midpoint_subdivide(V, F, levels)
    U = V / np.linalg.norm(V, axis=1, keepdims=True)
    rng = np.random.default_rng(seed)
    d = rng.standard_normal((6, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = 1 + (rng.uniform(0.2, 0.6, 6)[None, :] * np.exp(-((U @ d.T - 1) ** 2) / 0.08)).sum(axis=1)
    return U * r[:, None], F
