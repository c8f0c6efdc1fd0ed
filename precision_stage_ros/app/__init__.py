"""The applications: the precision-stage CLI and the process pipeline. Imports everything below; rclpy only through ros, lazily."""
