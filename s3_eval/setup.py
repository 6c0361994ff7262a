from setuptools import setup

PACKAGE = "s3_eval"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=[PACKAGE],
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    description="Evaluation runner: prompts x samples x retargeters through generation, "
                "retargeting and rollout, cached per sample (issue 15).",
    license="Apache-2.0",
)
