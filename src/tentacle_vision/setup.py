from glob import glob

from setuptools import find_packages, setup

package_name = 'tentacle_vision'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        # the ament index marker lets ROS tools (ament_index, ros2 run) find the package
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        # the shipped camera, tag layout, board and tag calibration (the repo's config/vision
        # links here), found from any directory (tentacle_model.paths)
        ('share/' + package_name + '/config/vision', glob('config/vision/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='TentaMorph-ROS maintainers',
    maintainer_email='maintainers@users.noreply.tentamorphros.example',
    description='Overhead-camera joint estimator of the TentaMorph chain (AprilTag/ArUco), '
                'and its calibration',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'joint_estimator = tentacle_vision.estimator_node:main',
            'tentacle-vision-calibrate = tentacle_vision.calibrate_cli:main',
        ],
    },
)
