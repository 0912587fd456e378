from setuptools import find_packages, setup

package_name = 'rths_actuator_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    package_data={package_name: ['data/*', 'config/*']},
    include_package_data=True,
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='RTHS maintainers',
    maintainer_email='maintainers@rths.example.org',
    description='Simulated servo-hydraulic actuator of the RTHS benchmark (Silva et al. 2020) with specimen, sensors, A/D and safety limits, and its node.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'actuator=rths_actuator_sim.node:main',
        ],
    },
)
