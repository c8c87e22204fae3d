//! Rust mirrors of the `liayn_msgs` ROS 2 interface package (`msg/*.msg`).
