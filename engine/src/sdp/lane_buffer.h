#pragma once
// Internal: the 64-byte aligned store of the batched kernels, with the recycling of large
// buffers between solves.

#include <cstddef>

namespace fdtune::sdp::detail {

/// A 64-byte aligned buffer of doubles that keeps its capacity (the batched kernels' lane store).
class LaneBuffer {
 public:
  LaneBuffer() = default;
  LaneBuffer(const LaneBuffer&) = delete;
  LaneBuffer& operator=(const LaneBuffer&) = delete;
  ~LaneBuffer();
  /// At least n doubles; a new allocation is zeroed (with `threads` threads when it is a recycled
  /// one), a kept one keeps its contents. Buffers of ≥ 32 MB (those glibc would map afresh, page
  /// by page, every time) are recycled: the last one released in the process is kept for the
  /// next reserve that fits it.
  void reserve(std::size_t n, int threads = 1);
  double* data() { return data_; }
  const double* data() const { return data_; }

 private:
  void* raw_ = nullptr;
  double* data_ = nullptr;
  std::size_t capacity_ = 0;
  std::size_t bytes_ = 0;  ///< of raw_
};

}  // namespace fdtune::sdp::detail
