//! ROS 2 plumbing for liayn.
