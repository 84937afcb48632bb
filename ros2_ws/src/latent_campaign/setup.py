from glob import glob

from setuptools import find_packages, setup

package_name = 'latent_campaign'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml') + glob('config/*.json')),
        ('share/' + package_name + '/config/profiles', glob('config/profiles/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='latent-policy developers',
    maintainer_email='dev@latent-policy.invalid',
    description=('The scripted study of Section 6 of the paper: campaign orchestrator, bag '
                 'replay and report.'),
    license='MIT',
    entry_points={
        'console_scripts': [
            'campaign = latent_campaign.campaign:main',
            'replay_bags = latent_campaign.replay:main',
            'predict_policy = latent_campaign.prediction:main',
            'reread_findings = latent_campaign.report:reread_main',
        ],
    },
)
