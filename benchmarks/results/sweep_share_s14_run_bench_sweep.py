"""bench_sweep.py of the source tree TREE (argv[1]), its scenes and kernels too (bench_sweep_host's finder)."""
import os, runpy, sys
tree = os.path.abspath(sys.argv.pop(1))
sys.path[:0] = [tree, os.path.join(tree, "benchmarks")]
from bench_sweep_host import _TreeSubpackages
sys.meta_path.insert(0, _TreeSubpackages())
sys.argv[0] = os.path.join(tree, "benchmarks", "bench_sweep.py")
runpy.run_path(sys.argv[0], run_name="__main__")
