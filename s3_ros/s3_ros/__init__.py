"""ROS plumbing the S3 nodes share (the core library in src/ stays free of rclpy)."""
