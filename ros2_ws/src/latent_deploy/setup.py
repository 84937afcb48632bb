from setuptools import find_packages, setup

package_name = 'latent_deploy'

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
    description=('Robot-style deployment of a trained visuomotor policy: policy bundles, the '
                 'visuomotor_policy managed node, the deploy command (trials, bag, video).'),
    license='MIT',
    entry_points={
        'console_scripts': [
            'visuomotor_policy = latent_deploy.policy_node:main',
            'deploy = latent_deploy.deploy:main',
            'export_policy = latent_deploy.bundle:main',
        ],
    },
)
