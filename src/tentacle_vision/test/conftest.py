"""Shared fixtures: the rig's config and a renderer of its default scene."""
from pathlib import Path

import numpy as np
import pytest

from tentacle_model import TendonDesign
from tentacle_vision.layout import TagLayout
from tentacle_sim.renderer import Renderer, Scene, default_camera

REPO = Path(__file__).resolve().parents[3]
CONFIG = REPO / "config" / "vision"
DESIGN_FILE = REPO / "config" / "designs" / "paper_initial.yaml"


@pytest.fixture(scope="session")
def config_dir() -> Path:
    return CONFIG


@pytest.fixture(scope="session")
def design_file() -> Path:
    return DESIGN_FILE


@pytest.fixture(scope="session")
def design() -> TendonDesign:
    return TendonDesign.from_yaml(DESIGN_FILE)


@pytest.fixture(scope="session")
def layout() -> TagLayout:
    return TagLayout.from_yaml(CONFIG / "tags.yaml")


@pytest.fixture(scope="session")
def scene(layout, design) -> Scene:
    return Scene(default_camera(), layout, np.asarray(design.link_lengths))


@pytest.fixture(scope="session")
def renderer(scene) -> Renderer:
    return Renderer(scene)


@pytest.fixture(scope="session")
def visible_configurations():
    def sample(renderer, count, seed=0, scale=1.0):
        """``count`` joint-angle vectors uniform within scale x the joint limits (±π/2) that
        keep every tag in the frame and apart (rejection sampling): (count, N) rad."""
        rng = np.random.default_rng(seed)
        lim = np.pi / 2 * scale
        out = []
        while len(out) < count:
            theta = rng.uniform(-lim, lim, len(renderer.scene.link_lengths))
            if renderer.visible(theta):
                out.append(theta)
        return np.array(out)

    return sample
