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
        # the rig's driver config and the emulated chain's non-idealities (the repo's
        # config/driver and config/emulation link here), found from any directory
        ('share/' + package_name + '/config/driver', glob('config/driver/*.yaml')),
        ('share/' + package_name + '/config/emulation', glob('config/emulation/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='TentaMorph-ROS maintainers',
    maintainer_email='maintainers@users.noreply.tentamorphros.example',
    description='Dynamixel XM430 winch driver (Protocol 2.0) and a byte-exact servo-bus emulator',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'driver_node = tentacle_driver.driver_node:main',
            'bus_emulator = tentacle_driver.emulator_node:main',
            'emulation-build = tentacle_driver.physical_chain:main',
        ],
    },
)
