"""S3 core library: plain Python and numpy, no rclpy; imported by nodes, tests and the CLI."""
