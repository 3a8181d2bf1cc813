from setuptools import find_packages, setup

package_name = 'beck_monitor'

setup(
    name=package_name,
    version='0.1.0',
    # The layers (engine, measure, core, ros, tools: test/test_layering.py) and their parts.
    packages=find_packages(include=[package_name, package_name + '.*']),
    # The node's Fast DDS profiles (beck_monitor/ros/dds.py), found beside its module.
    package_data={package_name + '.ros': ['fastdds.xml', 'fastdds_defaults.xml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', ['config/monitor.yaml']),
        ('share/' + package_name + '/launch', ['launch/monitor.launch.py']),
    ],
    python_requires='>=3.10',
    install_requires=['setuptools', 'numpy', 'scipy', 'PyYAML', 'tqdm', 'threadpoolctl'],
    extras_require={
        'test': [
            'pytest',
            'hypothesis',
            # test/test_package_layout.py builds the package with colcon, as a ROS user would.
            'colcon-core',
            'colcon-ros',
            'colcon-python-setup-py',
        ],
        'maps': ['matplotlib'],
        # beck_monitor.measure: vibration records as rosbag2 bags, read and written without ROS.
        'measure': ['rosbags'],
        # sweep, reliability and stability_map's cluster: dask.distributed, OpenTURNS, Parquet.
        'studies': ['dask', 'distributed', 'openturns', 'pyarrow'],
        # make lint: ruff (ruff.toml) and mypy (setup.cfg).
        'lint': ['ruff', 'mypy', 'scipy-stubs'],
    },
    zip_safe=True,
    maintainer='beck_monitor maintainers',
    maintainer_email='maintainers@beck-monitor.invalid',
    description='Flutter-stability monitor for a slender hull modelled as a Beck column.',
    license='Apache-2.0',
    # The monitor executable is a launcher that blocks SIGINT and SIGTERM before the
    # interpreter starts (scripts/monitor), then runs monitor_node.
    scripts=['scripts/monitor'],
    entry_points={
        'console_scripts': [
            'monitor_node = beck_monitor.ros.main:main',
            'query = beck_monitor.tools.query:main',
            'identify = beck_monitor.tools.identify:main',
            'replay = beck_monitor.tools.replay:main',
            'simulate = beck_monitor.tools.simulate:main',
            'scenario = beck_monitor.tools.scenario:main',
            'stability_map = beck_monitor.tools.stability_map:main',
            'sweep = beck_monitor.tools.sweep:main',
            'reliability = beck_monitor.tools.reliability:main',
        ],
    },
)
