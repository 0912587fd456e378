from setuptools import find_packages, setup

package_name = 'rths_compensator'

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
    description='Actuator delay compensators for RTHS (passthrough, model-based feedforward) and the compensator node.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'compensator=rths_compensator.node:main',
            'identify=rths_compensator.identify_node:main',
        ],
    },
)
