#pragma once
// Internal: a minimal fork-join loop for the engine's parallel passes.

#include <functional>

namespace fdtune::detail {

/// Runs fn(unit, worker) for unit in [0, units) on up to `threads` threads (dynamic assignment;
/// helper threads are kept between calls; a call made while another runs gets fresh threads;
/// worker in [0, threads) indexes per-thread scratch). The caller makes each unit write its own
/// output, so results do not depend on the thread count.
void parallel_for(int units, int threads, const std::function<void(int, int)>& fn);

}  // namespace fdtune::detail
