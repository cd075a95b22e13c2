from glob import glob

from setuptools import find_packages, setup

package_name = 'tentacle_driver'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        # the rig's driver config (the repo's config/driver links here), found from any directory
        ('share/' + package_name + '/config/driver', glob('config/driver/*.yaml')),
        # the U2D2's udev rule (docs/real-rig.md): /dev/u2d2, group dialout, latency timer 1 ms
        ('share/' + package_name + '/config/udev', glob('config/udev/*.rules')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='TentaMorph-ROS maintainers',
    maintainer_email='maintainers@users.noreply.tentamorphros.example',
    description='Dynamixel XM430 winch driver (Protocol 2.0, dynamixel-sdk)',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'driver_node = tentacle_driver.driver_node:main',
            'setup = tentacle_driver.setup_cli:main',
            'tentacle-driver = tentacle_driver.setup_cli:main',
        ],
    },
)
