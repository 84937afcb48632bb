from setuptools import find_packages, setup

package_name = 'generative_models'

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
    description=('beta-VAE and InfoGAN trajectory models: training, checkpoints, registry; the '
                 'trajectory_generator node.'),
    license='MIT',
    entry_points={
        'console_scripts': [
            'trajectory_generator = generative_models.generator_node:main',
            'train_generative_model = generative_models.training:main',
        ],
    },
)
