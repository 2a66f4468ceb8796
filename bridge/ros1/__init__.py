"""ROS 1 (rospy from Debian 12) side of the bridge: the LIO-SAM engine adapter and outputs.

Import ``bridge.ros1.ros1_path`` and call ``enable_ros1()`` before importing rospy or any
ROS 1 message module (ros-zenoh-integration.md section 4).
"""
