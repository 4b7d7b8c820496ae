"""usv_formation_msgs_py: topic names, QoS profiles, message conversions and the parameter bridge.

Import the submodules you need (``topics``, ``qos``, ``conversions``, ``validation``,
``parameters``); nothing is imported here so that ``topics`` and ``validation`` stay
cheap and ROS-free.
"""
