"""The one compiled part of terramesh: its kernels (src/terramesh/_kernels.c: validation, .inp digits, FE far field,
loaded through ctypes). Everything else about the package is in pyproject.toml."""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "terramesh._kernels",
            ["src/terramesh/_kernels.c"],
            depends=["src/terramesh/_kernels_idx.h"],
            # -ffp-contract=off: no FMA contraction, so the measures are the same on every CPU;
            # -fno-math-errno: sqrt and rint inline instead of libm calls; -fno-trapping-math:
            # the quality loop's selects if-converted, so it vectorises (no value changes: we
            # read no floating-point exception flags); -fno-wrapv undoes the -fwrapv of
            # Python's own CFLAGS, which setuptools passes first: with signed overflow defined,
            # GCC cannot widen the block loops' int indices and the quality loop ran at half
            # speed (0.21 vs 0.45 s at 31.5 M tets). No kernel relies on a signed overflow
            # (the hashes are unsigned; checked with -fsanitize=undefined, DESIGN.md).
            extra_compile_args=["-O3", "-fno-wrapv", "-fno-math-errno", "-fno-trapping-math", "-ffp-contract=off"],
        )
    ]
)
