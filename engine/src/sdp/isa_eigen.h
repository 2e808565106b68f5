#pragma once
// Included before anything else in the solver's per-level copies (engine/CMakeLists.txt): Eigen
// configured as in the baseline build — SSE packets, 16-byte alignment — whatever instruction set
// the copy is compiled for (fdtune's own lane code still sees it: the macros come back after).
// With AVX or AVX-512, Eigen would align fixed-size members to 32 or 64 bytes and allocate
// dynamic ones with its own offset scheme instead of malloc, which the baseline's free rejects;
// and its reductions would split their sums at the first 32- or 64-byte boundary of the data,
// wherever malloc's 16-byte-aligned blocks fall, so that results would depend on heap addresses
// (a reused workspace, another thread count). The compiler still uses the level's instructions
// (FMA, VEX encodings) in Eigen's code.
#pragma push_macro("__AVX__")
#pragma push_macro("__AVX2__")
#pragma push_macro("__FMA__")
#pragma push_macro("__F16C__")
#pragma push_macro("__AVX512F__")
#pragma push_macro("__AVX512DQ__")
#pragma push_macro("__AVX512CD__")
#pragma push_macro("__AVX512BW__")
#pragma push_macro("__AVX512VL__")
#undef __AVX__
#undef __AVX2__
#undef __FMA__
#undef __F16C__
#undef __AVX512F__
#undef __AVX512DQ__
#undef __AVX512CD__
#undef __AVX512BW__
#undef __AVX512VL__
#include <Eigen/src/Core/util/DisableStupidWarnings.h>
#include <Eigen/src/Core/util/Macros.h>
#include <Eigen/src/Core/util/ConfigureVectorization.h>
#include <Eigen/src/Core/util/ReenableStupidWarnings.h>
#pragma pop_macro("__AVX__")
#pragma pop_macro("__AVX2__")
#pragma pop_macro("__FMA__")
#pragma pop_macro("__F16C__")
#pragma pop_macro("__AVX512F__")
#pragma pop_macro("__AVX512DQ__")
#pragma pop_macro("__AVX512CD__")
#pragma pop_macro("__AVX512BW__")
#pragma pop_macro("__AVX512VL__")
