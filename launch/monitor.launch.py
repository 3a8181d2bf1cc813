"""Start the beck_monitor node: ``ros2 launch beck_monitor monitor.launch.py [name:=value ...]``.

Arguments (``ros2 launch beck_monitor monitor.launch.py --show-args`` lists them):

- ``namespace``: the node's namespace, e.g. ``/v1`` for one vehicle of several; its topics
  (``thrust``, ``stability_margin``, ...) and its service are relative, so they move with it;
- ``params_file``: a parameter file, default the installed ``config/monitor.yaml`` (keyed
  ``/**``, so it applies under any namespace);
- ``log_level``: ``debug``, ``info``, ``warn``, ``error`` or ``fatal``.
"""

from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

from launch import LaunchDescription

PACKAGE = 'beck_monitor'


def generate_launch_description() -> LaunchDescription:
    """The monitor node with its namespace, parameter file and log level as launch arguments.

    Returns
    -------
    LaunchDescription
        Three ``DeclareLaunchArgument`` actions and the node.
    """
    namespace = LaunchConfiguration('namespace')
    params_file = LaunchConfiguration('params_file')
    log_level = LaunchConfiguration('log_level')
    return LaunchDescription(
        [
            DeclareLaunchArgument(
                'namespace',
                default_value='',
                description='Namespace of the node and its topics, e.g. /v1 (empty: the root)',
            ),
            DeclareLaunchArgument(
                'params_file',
                # Resolved when launched, so the description also builds where the package is not
                # installed (a test from the source tree passes its own file).
                default_value=PathJoinSubstitution(
                    [FindPackageShare(PACKAGE), 'config', 'monitor.yaml']
                ),
                description='Parameter file of the node',
            ),
            DeclareLaunchArgument(
                'log_level',
                default_value='info',
                choices=['debug', 'info', 'warn', 'error', 'fatal'],
                description='Lowest severity the node logs',
            ),
            Node(
                package=PACKAGE,
                executable='monitor',
                namespace=namespace,
                parameters=[params_file],
                ros_arguments=['--log-level', log_level],
                output='screen',
                emulate_tty=True,
            ),
        ]
    )
