from setuptools import find_packages, setup

package_name = 'rths_bringup'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/launch', ['launch/rths.launch.xml']),
    ],
    package_data={package_name: ['data/*', 'config/*']},
    include_package_data=True,
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='RTHS maintainers',
    maintainer_email='maintainers@rths.example.org',
    description='Runs a configured virtual RTHS: the rths command line, run configurations, the rosbag2 recorder node and reports.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'recorder=rths_bringup.recorder_node:main',
            'loop_container=rths_bringup.container:main',
            'rths=rths_bringup.cli:main',
        ],
    },
)
