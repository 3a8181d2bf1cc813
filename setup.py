from setuptools import setup

package_name = 'beck_monitor'

setup(
    name=package_name,
    version='0.1.0',
    packages=[package_name],
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', ['config/monitor.yaml']),
    ],
    python_requires='>=3.10',
    install_requires=['setuptools', 'numpy', 'scipy', 'PyYAML'],
    extras_require={
        'test': [
            'pytest',
            'flake8',
            # Property tests of the engine at the extremes of its input range.
            'hypothesis',
            # make test names the OpenBLAS kernel each engine run uses.
            'threadpoolctl',
            # test/test_package_layout.py builds the package with colcon, as a ROS user would.
            'colcon-core',
            'colcon-ros',
            'colcon-python-setup-py',
        ],
        'maps': ['matplotlib'],
    },
    zip_safe=True,
    maintainer='beck_monitor maintainers',
    maintainer_email='maintainers@beck-monitor.invalid',
    description='Flutter-stability monitor for a slender hull modelled as a Beck column.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'monitor = beck_monitor.node:main',
            'query = beck_monitor.query:main',
            'scenario = beck_monitor.scenario:main',
            'stability_map = beck_monitor.stability_map:main',
        ],
    },
)
