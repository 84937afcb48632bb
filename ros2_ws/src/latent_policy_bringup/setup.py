from glob import glob

from setuptools import find_packages, setup

package_name = 'latent_policy_bringup'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='latent-policy developers',
    maintainer_email='dev@latent-policy.invalid',
    description=('The node table: every node parameter file, the graphs (simulation, '
                 'evaluation, training, deployment) as data, their launch files and the '
                 'generated docker/compose.yaml.'),
    license='MIT',
    entry_points={'console_scripts': []},
)
