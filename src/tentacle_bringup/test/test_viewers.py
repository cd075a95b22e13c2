"""The shipped viewer configurations (RViz, Foxglove) subscribe as the nodes publish."""
from pathlib import Path

from tentacle_interfaces import contract
from tentacle_model.frames import BASE_FRAME
from tentacle_model.names import joint_names

REPO = Path(__file__).resolve().parents[3]
NS = "/tentacle"


def display_topics(rviz: dict) -> dict:
    """{display class: (topic, reliability, durability)} of an RViz config."""
    out = {}
    for d in rviz["Visualization Manager"]["Displays"]:
        topic = d.get("Topic") or d.get("Description Topic")
        if topic:
            out[d["Class"]] = (topic["Value"], topic["Reliability Policy"], topic["Durability Policy"])
    return out


def test_rviz_config_subscribes_as_the_nodes_publish():
    import yaml

    from tentacle_ros.chain_tf import DESCRIPTION_QOS, DESCRIPTION_TOPIC

    rviz = yaml.safe_load((REPO / "config" / "viewers" / "tentacle.rviz").read_text())
    assert rviz["Visualization Manager"]["Global Options"]["Fixed Frame"] == BASE_FRAME
    classes = {d["Class"] for d in rviz["Visualization Manager"]["Displays"]}
    assert {"rviz_default_plugins/RobotModel", "rviz_default_plugins/TF"} <= classes
    topics = display_topics(rviz)
    assert topics["rviz_default_plugins/RobotModel"] == (f"{NS}/{DESCRIPTION_TOPIC}", "Reliable", "Transient Local")
    assert DESCRIPTION_QOS.durability.name == "TRANSIENT_LOCAL"
    for cls, name in (("rviz_default_plugins/MarkerArray", "markers"), ("rviz_default_plugins/PointStamped", "goal"),
                      ("rviz_default_plugins/Image", "image_raw")):
        topic, reliability, durability = topics[cls]
        qos = contract.TOPICS[name].qos
        assert topic == f"{NS}/{name}"
        # a reliable subscriber never matches a best-effort publisher; latched topics need a latched one
        assert reliability == ("Reliable" if qos.reliable else "Best Effort"), cls
        assert durability == ("Transient Local" if qos.latched else "Volatile"), cls


def test_foxglove_layout_shows_tf_markers_image_and_joint_angles(paper_design):
    import json

    layout = json.loads((REPO / "config" / "viewers" / "tentacle_layout.json").read_text())
    panels = layout["configById"]
    three_d, image, plot = panels["3D!tentacle"], panels["Image!camera"], panels["Plot!joints"]
    assert three_d["followTf"] == BASE_FRAME and f"{NS}/markers" in three_d["topics"]
    (urdf,) = [lay for lay in three_d["layers"].values() if lay["layerId"] == "foxglove.Urdf"]
    assert (urdf["sourceType"], urdf["topic"]) == ("topic", f"{NS}/robot_description")
    assert image["imageMode"]["imageTopic"] == f"{NS}/image_raw"
    assert [p["value"] for p in plot["paths"]] == \
        [f"{NS}/joint_states.position[{j}]" for j in range(paper_design.num_joints)]
    assert [p["label"] for p in plot["paths"]] == joint_names(paper_design.num_joints)
    used = json.dumps(layout["layout"])
    assert all(panel in used for panel in panels)  # every configured panel is on screen
