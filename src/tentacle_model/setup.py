from glob import glob

from setuptools import find_packages, setup

package_name = 'tentacle_model'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        # the ament index marker lets ROS tools (ament_index, ros2 run) find the package
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        # the shipped designs (the repo's config/designs links here): found through the
        # ament index from any directory (tentacle_model.paths)
        ('share/' + package_name + '/config/designs', glob('config/designs/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='TentaMorph-ROS maintainers',
    maintainer_email='maintainers@users.noreply.tentamorphros.example',
    description='Exact energy model of the TentaMorph tendon-driven planar chain',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'tentacle-model = tentacle_model.cli:main',
        ],
    },
)
