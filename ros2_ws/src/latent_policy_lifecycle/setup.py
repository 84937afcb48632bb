from setuptools import find_packages, setup

package_name = 'latent_policy_lifecycle'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='latent-policy developers',
    maintainer_email='dev@latent-policy.invalid',
    description=('The lifecycle manager of the graph (nav2_lifecycle_manager role): ordered '
                 'start-up and reverse shutdown of managed nodes, a heartbeat on /diagnostics.'),
    license='MIT',
    entry_points={
        'console_scripts': [
            'lifecycle_manager = latent_policy_lifecycle.manager_node:main',
        ],
    },
)
