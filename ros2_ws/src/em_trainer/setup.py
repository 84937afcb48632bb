from setuptools import find_packages, setup

package_name = 'em_trainer'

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
    description=('EM policy training (TRPO-style E-step, supervised M-step) with an image-input '
                 'policy over latent actions; the em_trainer node.'),
    license='MIT',
    entry_points={
        'console_scripts': [
            'em_trainer = em_trainer.trainer_node:main',
            'train_policy = em_trainer.cli:main',
        ],
    },
)
