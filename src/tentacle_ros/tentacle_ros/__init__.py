"""tentacle_ros: the ROS kit shared by every node of the workspace (imports rclpy or ROS messages).

* :mod:`.node_main`: the one ``main()`` of every node (:func:`~.node_main.spin_node`) and
  the last check before publishing (:func:`~.node_main.all_finite`, :class:`~.node_main.DropLog`).
* :mod:`.topic_owner`: a node notices a second publisher of a topic it owns.
* :mod:`.convert`: model <-> message conversions (TendonDesign, JointState).
* :mod:`.params`: every node's parameters declared, described and checked in one call
  (:func:`~.params.declare`, :class:`~.params.ParameterError`).

:mod:`tentacle_model` is the pure model: it imports none of this; every node (product or
stand-in) builds on it.
This ``__init__`` imports nothing, so a module that needs only one of them loads only that.
"""
