from setuptools import setup

PACKAGE = "s3_generator"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=[PACKAGE],
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/launch", ["launch/generate.yaml", "launch/generate_momask.yaml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    description="Generator node: turns prompt requests into N candidate human motions (issue 3).",
    license="Apache-2.0",
    entry_points={"console_scripts": [
        "generator = s3_generator.generator_node:main",
        "prompt = s3_generator.prompt_client:main",
    ]},
)
