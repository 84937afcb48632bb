from setuptools import find_packages, setup

package_name = 'latent_policy_commander'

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
    description=("The task-level client of the latent-policy graph (nav2_simple_commander's "
                 'BasicNavigator role): node processes, lifecycle up/down, select_model, '
                 'evaluate, train_policy, pick, showcase, record/stop; the bag_recorder node.'),
    license='MIT',
    entry_points={
        'console_scripts': [
            'bag_recorder = latent_policy_commander.recorder_node:main',
        ],
    },
)
