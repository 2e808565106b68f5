// The lane store's allocation: calloc'd, advised for transparent huge pages, and the largest
// released buffer kept for the next solve.
#include "lane_buffer.h"

#include "../parallel.h"

#if defined(__linux__)
#include <sys/mman.h>
#endif

#include <algorithm>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <mutex>
#include <new>
#include <utility>

namespace fdtune::sdp::detail {

namespace {
// A fresh mapping of a large store costs a page fault per page on first touch (the paper-size
// step's ~50 MB store: a fresh workspace's step takes ~10 % longer than a reused one's); the
// buffer released last is therefore kept for the next reserve of a similar size.
constexpr std::size_t kRecycleBytes = std::size_t(32) << 20;
std::mutex recycle_mutex;
void* recycled = nullptr;
std::size_t recycled_bytes = 0;

void release_buffer(void* raw, std::size_t bytes) {
  if (!raw) return;
  if (bytes >= kRecycleBytes) {
    std::lock_guard<std::mutex> lk(recycle_mutex);
    if (bytes > recycled_bytes) {  // (keep the larger one)
      std::swap(raw, recycled);
      recycled_bytes = bytes;
    }
  }
  std::free(raw);
}
}  // namespace

LaneBuffer::~LaneBuffer() { release_buffer(raw_, bytes_); }

void LaneBuffer::reserve(std::size_t n, int threads) {
  if (n <= capacity_) return;
  release_buffer(raw_, bytes_);
  raw_ = nullptr;
  data_ = nullptr;
  capacity_ = 0;
  bytes_ = 0;
  std::size_t bytes = n * sizeof(double) + 64;
  if (bytes >= kRecycleBytes) {
    std::lock_guard<std::mutex> lk(recycle_mutex);
    if (recycled && recycled_bytes >= bytes && recycled_bytes <= 2 * bytes) {
      raw_ = recycled;
      bytes = recycled_bytes;
      recycled = nullptr;
      recycled_bytes = 0;
    }
  }
  if (raw_) {  // recycled: zeroed here, in parallel (its pages are mapped already)
    const auto addr = reinterpret_cast<std::uintptr_t>(raw_);
    data_ = reinterpret_cast<double*>((addr + 63) & ~std::uintptr_t(63));
    capacity_ = (bytes - 64) / sizeof(double);
    bytes_ = bytes;
    constexpr int kParts = 16;
    const std::size_t part = (capacity_ + kParts - 1) / kParts;
    fdtune::detail::parallel_for(kParts, threads, [&](int i, int) {
      const std::size_t b = std::min(capacity_, i * part), e = std::min(capacity_, b + part);
      if (e > b) std::memset(static_cast<void*>(data_ + b), 0, (e - b) * sizeof(double));
    });
    return;
  }
  // calloc: zeroed (the kernels' unused lanes then hold finite values) without a pass over the
  // memory when it comes fresh from the system, as a large block does.
  raw_ = std::calloc(bytes, 1);
  if (!raw_) throw std::bad_alloc();
  bytes_ = bytes;
  const auto addr = reinterpret_cast<std::uintptr_t>(raw_);
  data_ = reinterpret_cast<double*>((addr + 63) & ~std::uintptr_t(63));
  capacity_ = n;
#ifdef MADV_HUGEPAGE
  // Transparent huge pages where the system offers them on request: at the paper's size the
  // store is ~95 MB, ~23 000 page faults of 4 KB against ~50 of 2 MB.
  const std::uintptr_t page = std::uintptr_t(2) << 20;
  const std::uintptr_t lo = (addr + page - 1) & ~(page - 1), hi = (addr + bytes) & ~(page - 1);
  if (hi > lo) madvise(reinterpret_cast<void*>(lo), hi - lo, MADV_HUGEPAGE);
#endif
}

}  // namespace fdtune::sdp::detail
