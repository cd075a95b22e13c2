"""End to end: bus_emulator with a physical chain and a true build + driver_node, real processes.

The winches are commanded over ``winch_commands``; ``true_joint_states`` must arrive at the
truth rate, follow the winches (close to the model of the drawing, but measurably off it: the
build's errors and the non-idealities), and driver_node must publish the latched ``design``.
"""
import os
import time
from pathlib import Path

import numpy as np
from rclpy.qos import DurabilityPolicy
from sensor_msgs.msg import JointState
from tentacle_interfaces.msg import TendonDesign as TendonDesignMsg

from tentacle_sim.physical_chain import NonIdealities, PhysicalChain, sample_build, write_build
from tentacle_model import TendonDesign, solve
from tentacle_interfaces.contract import qos_profile

REPO = Path(__file__).resolve().parents[3]
NS = "/tentacle"
DESIGN = REPO / "config/designs/paper_initial.yaml"
CHAIN = REPO / "config/emulation/physical_chain.yaml"


def test_true_joint_states_from_the_physical_chain(launch, ros, tmp_path):
    cfg_path = tmp_path / "rig.yaml"
    cfg_path.write_text((REPO / "config/driver/xm430_rig.yaml").read_text())
    build_path = tmp_path / "build.yaml"
    build = write_build(DESIGN, 7, build_path)
    assert TendonDesign.from_yaml(build_path) == build == sample_build(TendonDesign.from_yaml(DESIGN), seed=7)
    link = tmp_path / "bus"
    emulator = launch("tentacle_sim", "bus_emulator", "--ros-args", "-r", f"__ns:={NS}",
                      "-p", f"config:={cfg_path}", "-p", f"link:={link}",
                      "-p", f"physical_chain:={CHAIN}",
                      "-p", f"build_file:={build_path}", "-p", "truth_rate_hz:=100.0")
    ros.wait_for(lambda: link.exists(), 20, "the emulator's pty link")
    driver = launch("tentacle_driver", "driver_node", "--ros-args", "-r", f"__ns:={NS}",
                    "-p", f"config:={cfg_path}", "-p", f"port:={link}", "-p", f"design_file:={DESIGN}", "-p", "require_homing:=false")

    node = ros.node
    truth, states = [], []
    node.create_subscription(JointState, f"{NS}/true_joint_states", truth.append, qos_profile("true_joint_states"))
    node.create_subscription(JointState, f"{NS}/winch_states", states.append, qos_profile("winch_states"))
    commands = node.create_publisher(JointState, f"{NS}/winch_commands", qos_profile("winch_commands"))
    ros.wait_for(lambda: truth, 30, "true_joint_states from bus_emulator")
    assert truth[-1].name == ["joint_1", "joint_2", "joint_3"]
    assert max(map(abs, truth[-1].position)) < 1e-6  # settled straight at the homed winches
    ros.wait_for(lambda: states, 30, "winch_states from driver_node")

    # the design, latched: a subscriber that joins after it was published still gets it
    designs = []
    node.create_subscription(TendonDesignMsg, f"{NS}/design", designs.append, qos_profile("design"))
    ros.wait_for(lambda: designs, 15, "the latched design from driver_node")
    assert designs[0].name == "paper_initial"
    assert designs[0].digest == TendonDesign.from_yaml(DESIGN).digest()
    pubs = node.get_publishers_info_by_topic(f"{NS}/design")
    assert any(p.node_name == "driver_node" and p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
               for p in pubs)

    # the truth arrives at the truth rate, stamped in order
    n0 = len(truth)
    time.sleep(1.0)
    assert len(truth) - n0 >= 50, f"{len(truth) - n0} true_joint_states in 1 s at 100 Hz"
    stamps = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in truth[n0:]]
    assert all(b > a for a, b in zip(stamps, stamps[1:]))

    ros.wait_for(lambda: commands.get_subscription_count() > 0, 15, "driver subscribing winch_commands")
    design = TendonDesign.from_yaml(DESIGN)
    replica = PhysicalChain(build, NonIdealities.from_yaml(CHAIN))  # the same chain, in process

    def latest_winches():
        # the driver publishes the servos it could read this cycle: a busy machine gives a
        # partial message now and then, so take the latest that holds both winches
        msg = next((m for m in reversed(states) if {"winch_1", "winch_2"} <= set(m.name)), None)
        return None if msg is None else np.array([msg.position[msg.name.index(n)] for n in ("winch_1", "winch_2")])

    start = np.zeros(2)
    for goal in ([1.5, 0.5], [0.8, 0.2]):  # wind, then unwind part of the way
        def reached():
            commands.publish(JointState(name=["winch_1", "winch_2"], position=goal))
            time.sleep(0.05)
            winches = latest_winches()
            return winches is not None and np.abs(winches - goal).max() < 2e-3
        ros.wait_for(reached, 20, f"the winches at {goal}")

        def settled():
            commands.publish(JointState(name=["winch_1", "winch_2"], position=goal))
            time.sleep(0.1)
            return len(truth) > 2 and truth[-1].position == truth[-2].position  # a still winch: a still chain
        ros.wait_for(settled, 15, "the true chain at rest")
        true_angles = np.array(truth[-1].position)
        end = latest_winches()  # where the servos stopped (the goal, to a tick)
        # the chain is rate independent, so any sampling of a monotone leg gives the state of a
        # straight path to its end; the servo's profile overshoots its goal by up to a tick
        # (1.5 mrad) and comes back, a small reversal the friction remembers (~1e-3 rad)
        for t in np.linspace(0.0, 1.0, 41)[1:]:
            replica.step(start + (end - start) * t)
        start = end
        assert np.abs(true_angles - replica.joint_angles).max() < 5e-3, (true_angles, replica.joint_angles)
        model = solve(design, end).joint_angles
        error = np.abs(true_angles - model).max()
        assert 0.01 < error < 0.3, (true_angles, model)  # close to the drawing's model, measurably off it

    # the servos carry the physical chain's load: winch 1's effort is its holding torque, which
    # depends on the path (winding and unwinding branches differ by the capstan's e^{2μβ}: the
    # overshoot's reversal moves it between them), so only its size is checked here
    effort = states[-1].effort[states[-1].name.index("winch_1")]
    unit = 2.69e-3 * 1.78  # N m per Present Current unit of the XM430-W350 (the driver's k_t)
    assert 0.5 < effort / replica.winch_torque[0] < 2.0, (effort, replica.winch_torque)
    ideal = float(solve(design, start).tension[0]) * float(design.winch_radii[0])
    assert effort > 0.02 and abs(effort - ideal) > 2 * unit, (effort, ideal)

    assert driver.stop() == 0
    assert emulator.stop() == 0 and not os.path.lexists(link)
    for proc in (driver, emulator):
        assert not proc.alive()
        assert not os.path.exists(f"/proc/{proc.proc.pid}")
