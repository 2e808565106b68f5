#pragma once
// Included before anything else in the solver's per-level copies (engine/CMakeLists.txt): Eigen
// configured as in the baseline build, whatever instruction set the copy is compiled for, so that
// the matrices the engine and a copy hand each other are laid out and allocated alike. With AVX
// or AVX-512, Eigen would align fixed-size members to 32 or 64 bytes (EIGEN_MAX_ALIGN_BYTES caps
// that) and allocate dynamic ones with its own offset scheme instead of malloc, which the
// baseline's free would not recognise (EIGEN_DEFAULT_ALIGN_BYTES, which ConfigureVectorization.h
// sets to the instruction set's ideal alignment even under the cap, is reset here before Eigen's
// Memory.h reads it). Eigen's code assumes only EIGEN_MAX_ALIGN_BYTES of its data.

#define EIGEN_MAX_ALIGN_BYTES 16
#include <Eigen/src/Core/util/DisableStupidWarnings.h>
#include <Eigen/src/Core/util/Macros.h>
#include <Eigen/src/Core/util/ConfigureVectorization.h>
#include <Eigen/src/Core/util/ReenableStupidWarnings.h>
#undef EIGEN_DEFAULT_ALIGN_BYTES
#define EIGEN_DEFAULT_ALIGN_BYTES 16
