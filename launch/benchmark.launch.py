"""Launch the stage, controller and logger with the bundled benchmark.

For a ROS 2 distro install (`ros2 launch precision_stage_ros benchmark.launch.py
mode:=fixed log:=/tmp/fixed.mcap`). The pip-wheel setup of this repository has
no `launch` package, so `precision-stage benchmark` is the way to run it there.
"""

from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, RegisterEventHandler, Shutdown
from launch.event_handlers import OnProcessExit
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description() -> LaunchDescription:
    params = str(Path(get_package_share_directory("precision_stage_ros")) / "config"
                 / "benchmark.yaml")
    common = {"use_sim_time": True}
    logger = Node(package="precision_stage_ros", executable="logger_node", name="logger",
                  parameters=[params, common, {"output_path": LaunchConfiguration("log")}])
    controller = Node(package="precision_stage_ros", executable="controller_node",
                      name="controller",
                      parameters=[params, common, {"mode": LaunchConfiguration("mode")}])
    stage = Node(package="precision_stage_ros", executable="stage_node", name="stage",
                 parameters=[params, common], output="screen")
    return LaunchDescription([
        DeclareLaunchArgument("mode", default_value="adaptive",
                              description="adaptive or fixed"),
        DeclareLaunchArgument("log", default_value="run.mcap",
                              description="MCAP file the logger writes"),
        logger, controller, stage,
        # The logger is the last to finish; the launch ends with it.
        RegisterEventHandler(OnProcessExit(target_action=logger, on_exit=[Shutdown()])),
    ])
