// Run-time CPU dispatch for the hot loops: GRANFLOW_HOT_LOOP on a function makes GCC (and clang) compile it
// twice, for AVX2 and for plain x86-64, and pick the clone when the program loads (an ifunc, by the CPU's
// cpuid), so one build runs on any x86-64 and uses AVX2 where there is one. Only AVX2 is asked for, not FMA:
// the AVX2 clone does the same IEEE operations in the same order (no contraction of a * b + c, whose
// rounding would differ), so both clones give the same bits; what it gains is the three-operand VEX encoding
// (fewer register copies and spills: 2,950,852,131 -> 2,440,338,767 instructions in the benchmark's pair loop,
// bench/README.md "DEM throughput against LAMMPS"). Elsewhere (other compilers or CPUs) it is empty.
#pragma once

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__)) && !defined(GRANFLOW_NO_CLONES)
#define GRANFLOW_HOT_LOOP __attribute__((target_clones("avx2", "default")))
#else
#define GRANFLOW_HOT_LOOP
#endif
