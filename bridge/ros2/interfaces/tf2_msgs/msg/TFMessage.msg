# The transforms broadcast on /tf and /tf_static (tf2_msgs/msg/TFMessage, ROS 2 Jazzy).
geometry_msgs/TransformStamped[] transforms
