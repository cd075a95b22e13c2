from glob import glob

from setuptools import find_packages, setup

package_name = 'tentacle_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        # the emulated chain's non-idealities (the repo's config/emulation links here),
        # found from any directory (tentacle_model.paths)
        ('share/' + package_name + '/config/emulation', glob('config/emulation/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='TentaMorph-ROS maintainers',
    maintainer_email='maintainers@users.noreply.tentamorphros.example',
    description='Every hardware stand-in of the TentaMorph rig: the simulated tentacle, the '
                'Protocol 2.0 servo-bus emulator with its physical chain, and the rendered camera',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'sim_node = tentacle_sim.sim_node:main',
            'bus_emulator = tentacle_sim.emulator_node:main',
            'fault = tentacle_sim.fault_cli:main',
            'tentacle-emulator-fault = tentacle_sim.fault_cli:main',
            'emulation-build = tentacle_sim.physical_chain:main',
            'render_publisher = tentacle_sim.render_node:main',
            'tentacle-vision-render = tentacle_sim.render_cli:main',
        ],
    },
)
