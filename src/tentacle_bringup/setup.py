from glob import glob

from setuptools import find_packages, setup

package_name = 'tentacle_bringup'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        # the ament index marker lets ROS tools (ament_index, ros2 run) find the package
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        # the graphs' parameter files (the runner and the launch files read them from here)
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        # the nodes' DDS transports (graphs.dds_profile)
        ('share/' + package_name + '/config', ['config/fastdds.xml']),
        # RViz config and Foxglove layout (config/viewers at the repository root links here)
        ('share/' + package_name + '/config/viewers', glob('config/viewers/*')),
        # for `ros2 launch tentacle_bringup <graph>.launch.py` on a full ROS 2 install
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='TentaMorph-ROS maintainers',
    maintainer_email='maintainers@users.noreply.tentamorphros.example',
    description='TentaMorph graphs (sim, rig, emulated), their parameter files and a wheel-only runner',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'bringup = tentacle_bringup.cli:main',
            'tentacle-bringup = tentacle_bringup.cli:main',
            'experiment = tentacle_bringup.experiment:main',
            'tentacle-experiment = tentacle_bringup.experiment:main',
            # the lab's day-to-day commands: the graph's services, and /diagnostics
            'rig = tentacle_bringup.rig_cli:main',
            'tentacle-rig = tentacle_bringup.rig_cli:main',
            'diag = tentacle_bringup.diag_cli:main',
            'tentacle-diag = tentacle_bringup.diag_cli:main',
        ],
    },
)
