"""Build hook: the wheel carries ``recipes/`` as package data ``torchrl_crowd/_recipes/``.

The top-level ``recipes/`` folder is the one copy in the source tree (what users read and edit);
``build_py`` copies its YAML files into the built package so ``torchrl-crowd train smoke`` finds
them in an installed wheel (:func:`torchrl_crowd.recipes.find_recipe`). Everything else is in
``pyproject.toml``.
"""
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

RECIPES = Path(__file__).resolve().parent / "recipes"
PACKAGED = Path("torchrl_crowd") / "_recipes"


class BuildPyWithRecipes(build_py):
    """``build_py`` plus ``recipes/**/*.yaml`` -> ``<build_lib>/torchrl_crowd/_recipes/``."""

    def run(self):
        super().run()
        if not RECIPES.is_dir():
            raise FileNotFoundError(f"{RECIPES}: the recipes folder is missing from the source tree (an sdist without "
                                    f"it?); MANIFEST.in must include recipes/.")
        for source in sorted(RECIPES.rglob("*.yaml")):
            target = Path(self.build_lib) / PACKAGED / source.relative_to(RECIPES)
            self.mkpath(str(target.parent))
            self.copy_file(str(source), str(target))


setup(cmdclass={"build_py": BuildPyWithRecipes})
