from setuptools import setup

PACKAGE = "s3_retarget"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=[PACKAGE],
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/launch", ["launch/sample_retarget.yaml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    description="Retargeter node: candidates to 50 Hz G1 references (issue 4).",
    license="Apache-2.0",
    entry_points={"console_scripts": ["retargeter = s3_retarget.retarget_node:main"]},
)
