// Function multi-versioning for the per-pixel loops of flow detection.
#pragma once

// The hot loops are plain loops written for GCC's auto-vectoriser. On x86-64 GCC also emits an
// x86-64-v4 (AVX-512) and an AVX2 clone of each function marked STEREOFLOW_CLONES and picks one
// at load time (ifunc), so one binary runs on any x86-64 and uses 512- or 256-bit vectors where
// the CPU has them. x86-64-v4 includes FMA: the project compiles with -ffp-contract=off
// (CMakeLists.txt) so that no clone fuses a*b+c, and every clone gives the same bits. Off under
// ASan and TSan (ifunc resolvers run before the sanitizer runtime: the TSan build segfaulted at
// load) and when STEREOFLOW_NO_CLONES is defined.
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && \
    !defined(__SANITIZE_ADDRESS__) && !defined(__SANITIZE_THREAD__) && \
    !defined(STEREOFLOW_NO_CLONES)
#define STEREOFLOW_CLONES __attribute__((target_clones("arch=x86-64-v4", "avx2", "default")))
#else
#define STEREOFLOW_CLONES
#endif
