"""One import name in site-packages: the design card's folders install as parts of `pcc`.

The folders stay where the design card puts them (simulator/, firmware_protocol/, gateway/,
runtime/, models/ beside pcc/); the build maps each to `pcc.<folder>`, so `pip install` puts `pcc`
alone in site-packages and nothing collides with another project's `models` or `simulator`.
Everything else about the package is in pyproject.toml.
"""

from setuptools import find_packages, setup

#: import name -> folder
PARTS = {"pcc": "pcc", **{f"pcc.{folder}": folder for folder in
                          ("simulator", "firmware_protocol", "gateway", "runtime", "models")}}

packages = [name for name, folder in PARTS.items()]
for name, folder in PARTS.items():
    packages += [f"{name}.{sub}" for sub in find_packages(folder)]

if __name__ == "__main__":  # the build backend runs this file as __main__; tests import it for the map
    setup(packages=packages, package_dir=PARTS)
