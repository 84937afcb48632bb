from setuptools import find_packages, setup

package_name = 'evaluator'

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
    description=('Generative-model measures (DiP/DiR, L3, precision/recall, Pearson, ARD); the '
                 'evaluator node and offline bag recomputation.'),
    license='MIT',
    entry_points={
        'console_scripts': [
            'evaluator = evaluator.evaluator_node:main',
            'replay_evaluation = evaluator.offline:main',
        ],
    },
)
