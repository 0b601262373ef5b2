"""Build of the compiled parts; everything else about the package is in pyproject.toml."""

from Cython.Build import cythonize
from setuptools import Extension, setup

# No FMA contraction, and libm calls kept as calls (GCC otherwise turns pow(x, 2.0) into x * x):
# the compiled parts round exactly as the Python arithmetic they replaced does.
FLAGS = ["-O2", "-ffp-contract=off", "-fno-builtin"]

MODULES = {"aircatch.control.cascade": "src/aircatch/control/cascade.pyx",
           "aircatch.world.clearance": "src/aircatch/world/clearance.pyx",
           "aircatch.world.aero": "src/aircatch/world/aero.pyx",
           "aircatch.world.body_states": "src/aircatch/world/body_states.pyx"}

setup(ext_modules=cythonize([Extension(name, [src], extra_compile_args=FLAGS) for name, src in MODULES.items()],
                            language_level=3, include_path=["src"]))
