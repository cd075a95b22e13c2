"""Shared fixtures: the rig's config and a renderer of its default scene."""
import threading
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


class Inbox:
    """The messages of one topic (relative names in /tentacle) the test's node received."""

    def __init__(self, ros, msg_type, topic):
        from tentacle_interfaces import contract

        self.items, self.lock = [], threading.Lock()
        ros.node.create_subscription(msg_type, f"/tentacle/{topic}" if not topic.startswith("/") else topic,
                                     self._add, contract.qos_profile(topic))

    def _add(self, msg):
        with self.lock:
            self.items.append(msg)

    def __len__(self):
        with self.lock:
            return len(self.items)

    def estimator_values(self) -> dict:
        """The latest joint_estimator status's key-value pairs on /diagnostics ({} before any)."""
        with self.lock:
            for msg in reversed(self.items):
                for status in msg.status:
                    if status.name == "tentacle_vision: joint_estimator":
                        return {kv.key: kv.value for kv in status.values}
        return {}


@pytest.fixture
def inbox(ros):
    """``inbox(msg_type, topic)``: an :class:`Inbox` on the test's node."""
    return lambda msg_type, topic: Inbox(ros, msg_type, topic)
