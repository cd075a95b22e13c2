"""A node that owns topics notices when another node publishes one of them too.

Two sources of ``joint_states`` in one namespace (two sim nodes, or a sim node and the
camera estimator) interleave on the wire and every subscriber takes both streams as one.
:class:`TopicOwner` checks the graph on a timer (``count_publishers``; the publishers'
node names only when there are several), logs a warning naming the topic and the other
node(s) when one appears and an info line when the node is alone again, and keeps
:attr:`TopicOwner.others` for a node's diagnostics. Imports rclpy: only node modules use it.
"""
from __future__ import annotations

CHECK_PERIOD = 0.5  # s between graph checks: a second publisher is reported within ~this + discovery
# What DDS discovery reports for a publisher whose node it has not yet matched to a name.
UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"
UNNAMED = "a node not yet known by name"


def _full_name(namespace: str, name: str) -> str:
    return f"{namespace.rstrip('/')}/{name}"


class TopicOwner:
    """Watches ``topics`` (names as the node publishes them) of ``node``, which publishes
    each of them once. ``others``: topic name -> the other publishers' node names, sorted
    (a node of the same name as this one, e.g. a second sim_node, appears under that name).
    """

    def __init__(self, node, topics, period: float = CHECK_PERIOD):
        self.node = node
        self.topics = {name: node.resolve_topic_name(name) for name in topics}
        self.others: dict[str, list[str]] = {}
        self._me = node.get_fully_qualified_name()
        self._unnamed: set[str] = set()  # topics whose other publisher had no node name at the last check
        self.timer = node.create_timer(period, self.check)

    def other_publishers(self, full_topic: str) -> list[str]:
        if self.node.count_publishers(full_topic) <= 1:
            return []
        names = [_full_name(i.node_namespace, i.node_name)
                 for i in self.node.get_publishers_info_by_topic(full_topic)]
        if self._me in names:
            names.remove(self._me)  # this node's own publisher (one per topic)
        return sorted(names)

    def check(self) -> None:
        for name, full in self.topics.items():
            others = self.other_publishers(full)
            if any(UNKNOWN_NODE in o for o in others) and name not in self._unnamed:
                self._unnamed.add(name)  # its endpoint came before its node's name: one more check
                continue
            self._unnamed.discard(name)
            others = [UNNAMED if UNKNOWN_NODE in o else o for o in others]
            if others == self.others.get(name, []):
                continue
            if others:
                self.others[name] = others
                self.node.get_logger().warning(
                    f"{full}: also published by {', '.join(others)} (a second publisher of a topic this "
                    f"node owns: subscribers get both streams interleaved; one source per namespace)")
            else:
                del self.others[name]
                self.node.get_logger().info(f"{full}: this node is its only publisher again")

    def summary(self) -> str:
        """``'joint_states: /ns/other; ...'`` for the shared topics, '' when alone."""
        return "; ".join(f"{name}: {', '.join(others)}" for name, others in sorted(self.others.items()))
