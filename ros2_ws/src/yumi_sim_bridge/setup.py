from setuptools import find_packages, setup

package_name = 'yumi_sim_bridge'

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
    description=('YuMi pick scene in pybullet: batched kinematics, camera, task sampling and '
                 'reward, demonstration planner; the yumi_sim node.'),
    license='MIT',
    entry_points={
        'console_scripts': [
            'yumi_sim = yumi_sim_bridge.sim_node:main',
            'build_demonstrations = yumi_sim_bridge.demonstrations:main',
        ],
    },
)
