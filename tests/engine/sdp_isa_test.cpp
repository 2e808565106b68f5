// Instruction-set dispatch of the SDP solver: every level this build has and the CPU supports
// solves the same problems as the baseline (same statuses and iteration counts, optimum to
// 1e-9 relative: the levels with FMA round their multiply-adds once, so the last digits differ),
// with every block feasible at its solution; FDTUNE_ISA's parsing and its errors.
#include "sdp/isa.h"

#include "fdtune/engine/sdp/frequency_lmi.h"
#include "fdtune/engine/sdp/isa.h"
#include "fdtune/testing/synthetic.h"

#include "test_utilities.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <stdexcept>
#include <string>

namespace fdtune::sdp {
namespace {

using detail::IsaLevel;
using ::testing::HasSubstr;

/// LPV, H2 + H∞, integral action (SyntheticOptions' defaults) at the given size.
SyntheticOptions opts(int outputs, int points, int freqs, int order, unsigned seed) {
  return {.outputs = outputs, .points = points, .frequencies = freqs, .chain_order = order, .seed = seed};
}

std::vector<IsaLevel> runnable_levels() {
  std::vector<IsaLevel> out;
  for (IsaLevel l : detail::kIsaLevels)
    if (detail::isa_entry(l) && detail::cpu_supports(l)) out.push_back(l);
  return out;
}

void expect_same_solve(const Result& a, const Result& base, const std::string& what) {
  SCOPED_TRACE(what);
  ASSERT_EQ(a.status, base.status) << a.message;
  EXPECT_EQ(a.iterations, base.iterations);
  EXPECT_TRUE(test::CompareScalars(a.objective, base.objective, 1e-9, 1e-12));
}

TEST(SdpIsa, EveryLevelSolvesLikeTheBaseline) {
  // 3×3 (the paper's shape, partial last batch) and SISO shapes, batched and block by block.
  const std::vector<IsaLevel> levels = runnable_levels();
  std::printf("levels run:");
  for (IsaLevel l : levels) std::printf(" %s", detail::isa_entry(l)->name);
  std::printf("\n");
  for (const SyntheticOptions& o : {opts(3, 2, 21, 2, 501), opts(1, 3, 29, 4, 502)})
    for (bool batched : {true, false}) {
      const SyntheticInstance inst = make_synthetic_instance(o);
      Options opt;
      opt.batched = batched;
      const Result base = detail::isa_entry(IsaLevel::Generic)->solve_structured(inst.problem, opt, nullptr);
      ASSERT_EQ(base.status, Status::Optimal) << base.message;
      for (IsaLevel l : levels) {
        const detail::IsaEntry& e = *detail::isa_entry(l);
        const std::string what = std::string(e.name) + ", outputs " + std::to_string(o.outputs) +
                                 (batched ? ", batched" : ", block by block");
        const Result r = e.solve_structured(inst.problem, opt, nullptr);
        expect_same_solve(r, base, what);
        const std::vector<double> eig = scaled_min_eigenvalues(inst.problem, r);
        EXPECT_GE(*std::min_element(eig.begin(), eig.end()), -1e-8) << what << ": worst scaled min eigenvalue";
      }
    }
}

TEST(SdpIsa, EveryLevelSolvesTheSdpaFormLikeTheBaseline) {
  const SdpaExport ex = to_sdpa(make_synthetic_instance(opts(1, 2, 12, 3, 503)).problem);
  const Result base = detail::isa_entry(IsaLevel::Generic)->solve_sdpa(ex.sdpa, {}, nullptr);
  ASSERT_EQ(base.status, Status::Optimal) << base.message;
  for (IsaLevel l : runnable_levels()) {
    const detail::IsaEntry& e = *detail::isa_entry(l);
    expect_same_solve(e.solve_sdpa(ex.sdpa, {}, nullptr), base, e.name);
  }
}

TEST(SdpIsa, TheActiveLevelIsTheHighestRunnableUnlessFdtuneIsaIsSet) {
  const std::vector<IsaLevel> levels = runnable_levels();
  if (std::getenv("FDTUNE_ISA")) GTEST_SKIP() << "FDTUNE_ISA is set: the active level is the one it names";
  EXPECT_STREQ(isa_level(), detail::isa_entry(levels.back())->name);
}

bool only_generic(IsaLevel l) { return l == IsaLevel::Generic; }
bool every_level(IsaLevel) { return true; }

TEST(SdpIsa, FdtuneIsaNamesALevelOrIsRejected) {
  EXPECT_EQ(detail::choose_isa("", only_generic), IsaLevel::Generic);
  try {
    (void)detail::choose_isa("avx9", every_level);
    FAIL() << "an unknown level was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("FDTUNE_ISA"));
    EXPECT_THAT(e.what(), HasSubstr("avx9"));
  }
  const char* names[] = {"generic", "v3", "v4"};
  IsaLevel highest = IsaLevel::Generic;
  for (IsaLevel l : detail::kIsaLevels) {
    const char* name = names[static_cast<int>(l)];
    SCOPED_TRACE(name);
    if (!detail::isa_entry(l)) {  // a level this build has no copy of
      try {
        (void)detail::choose_isa(name, every_level);
        FAIL() << "a level the build lacks was accepted";
      } catch (const std::invalid_argument& e) {
        EXPECT_THAT(e.what(), HasSubstr("not in this build"));
      }
      continue;
    }
    highest = l;
    EXPECT_EQ(detail::choose_isa(name, every_level), l);
    if (l == IsaLevel::Generic) continue;
    EXPECT_EQ(detail::choose_isa(std::string("x86-64-") + name, every_level), l);
    try {  // a level the CPU lacks: an error, not the illegal instruction running it would raise
      (void)detail::choose_isa(name, only_generic);
      FAIL() << "a level the CPU lacks was accepted";
    } catch (const std::invalid_argument& e) {
      EXPECT_THAT(e.what(), HasSubstr(std::string("FDTUNE_ISA: ") + detail::isa_entry(l)->name));
      EXPECT_THAT(e.what(), HasSubstr("CPU lacks"));
    }
  }
  EXPECT_EQ(detail::choose_isa("", every_level), highest);
}

}  // namespace
}  // namespace fdtune::sdp
