import os
from glob import glob

from setuptools import find_packages, setup

package_name = 'tentacle_policy'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        # the ament index marker lets ROS tools (ament_index, ros2 run) find the package
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ] + [
        # the shipped policies (the repo's config/policies links here), so `policy:=<name>`
        # works from any directory (tentacle_model.paths)
        (os.path.join('share', package_name, 'config', 'policies', os.path.basename(d)),
         glob(os.path.join(d, 'policy.*')))
        for d in sorted(glob('config/policies/*')) if os.path.isfile(os.path.join(d, 'policy.json'))
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='TentaMorph-ROS maintainers',
    maintainer_email='maintainers@users.noreply.tentamorphros.example',
    description='TentaMorph policy side: policy node, MCAP recorder, replay analysis',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'recorder = tentacle_policy.recorder:main',
            'policy_node = tentacle_policy.policy_node:main',
            'analyze = tentacle_policy.analyze:main',
            'tentacle-analyze = tentacle_policy.analyze:main',
            'recover = tentacle_policy.recover_cli:main',
            'tentacle-recover = tentacle_policy.recover_cli:main',
            'identify = tentacle_policy.identify_cli:main',
            'tentacle-identify = tentacle_policy.identify_cli:main',
        ],
    },
)
