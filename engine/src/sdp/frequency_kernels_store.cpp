// The batched kernels' set-up and lane store: batches and their shapes, the store's layout and
// constant data, and the core's access to a stored block (read, write, correct, keep_direction).
#include "frequency_kernels.h"

#include <algorithm>
#include <cstring>

namespace fdtune::sdp::detail {

FrequencyKernels::FrequencyKernels(const std::vector<std::unique_ptr<FrequencyBlock>>& blocks,
                                   const std::vector<std::vector<int>>& group_blocks, const std::vector<int>& point_first,
                                   detail::LaneBuffer* data, int threads)
    : blocks_(blocks), groups_(group_blocks), data_(data ? *data : own_data_), threads_(std::max(1, threads)) {
  const int ng = static_cast<int>(groups_.size());
  for (size_t pt = 0; pt < point_first.size(); ++pt) {
    const int end = pt + 1 < point_first.size() ? point_first[pt + 1] : ng;
    point_batch0_.push_back(static_cast<int>(bstart_.size()));
    for (int g0 = point_first[pt]; g0 < end; g0 += kBatch) {
      bstart_.push_back(g0);
      bpoint_.push_back({static_cast<int>(pt), g0 - point_first[pt]});
    }
  }
  if (bstart_.empty() || bstart_[0] != 0) {  // (no points: every kBatch groups)
    bstart_.clear();
    bpoint_.clear();
    for (int g0 = 0; g0 < ng; g0 += kBatch) bstart_.push_back(g0);
  }
  bstart_.push_back(ng);
  batch_of_.assign(static_cast<size_t>(ng), 0);
  for (size_t b = 0; b + 1 < bstart_.size(); ++b) {
    for (int g = bstart_[b]; g < bstart_[b + 1]; ++g) batch_of_[g] = static_cast<int>(b);
    shape_.push_back(classify(bstart_[b], bstart_[b + 1] - bstart_[b]));
    head_off_.push_back(static_cast<int>(heads_.size()));
    for (int j : groups_[bstart_[b]]) heads_.push_back({blocks_[j]->num_local(), blocks_[j]->gamma(), &blocks_[j]->extras_list()});
  }
  head_off_.push_back(static_cast<int>(heads_.size()));
  layout(threads);
  u0_lanes_.resize(kMaxG * shape_.size());
}

void FrequencyKernels::set_direction_map(std::function<void(int, int, lanes::V*)> fn) {
  direction_map_ = std::move(fn);
  prep_lanes_.resize(2 * kMaxG * shape_.size());
}

void FrequencyKernels::corrector_lanes(int pi, int k0, double target, lanes::V* gv) const {
  const int b = point_batch0_[static_cast<size_t>(pi)] + k0 / kBatch;
  const V* keep = prep_lanes_.data() + static_cast<size_t>(b) * 2 * kMaxG;
  dispatch_code(shape_[b], [&](auto n, auto r, auto q) {
    constexpr int D2 = batch::FrequencyDirection<decltype(n)::value, decltype(r)::value, decltype(q)::value>::D2;
    const V tv = lanes::splat(target);
    for (int t = 0; t < D2; ++t) gv[t] = keep[t] + tv * keep[kMaxG + t];  // (no γ: direction maps come with fused passes)
  });
}

void FrequencyKernels::read(const detail::Workspace<cd>& ws, int j, Field f, Eigen::MatrixXcd& out) const {
  const int n = blocks_[j]->size();
  with_block_state(ws, j, [&](const auto& st, int lane, int) {
    const auto& H = field(st, f);
    out.resize(n, n);
    int k = 0;
    for (int c = 0; c < n; ++c) {
      out(c, c) = cd(H.d[c][lane], 0.0);
      for (int r = c + 1; r < n; ++r, ++k) {
        out(r, c) = cd(H.o[k].re[lane], H.o[k].im[lane]);
        out(c, r) = std::conj(out(r, c));
      }
    }
  });
}

void FrequencyKernels::write(detail::Workspace<cd>& ws, int j, Field f, const Eigen::MatrixXcd& in) const {
  const int n = blocks_[j]->size();
  with_block_state(ws, j, [&](auto& st, int lane, int end) {
    auto& H = field(st, f);
    int k = 0;  // (the Hermitian part of in)
    for (int c = 0; c < n; ++c) {
      for (int l = lane; l < end; ++l) H.d[c][l] = in(c, c).real();
      for (int r = c + 1; r < n; ++r, ++k) {
        const cd v = 0.5 * (in(r, c) + std::conj(in(c, r)));
        for (int l = lane; l < end; ++l) {
          H.o[k].re[l] = v.real();
          H.o[k].im[l] = v.imag();
        }
      }
    }
  });
}

void FrequencyKernels::correct(detail::Workspace<cd>& ws, int j, const Eigen::MatrixXcd& Wc,
                               Eigen::VectorXd& rgc) const {
  const int g = block_group_[j], b = batch_of_[g];
  dispatch_code(shape_[b], [&](auto n, auto r, auto q) {
    correct_t<decltype(n)::value, decltype(r)::value, decltype(q)::value>(ws, j, Wc, rgc);
  });
}

template <int N, int R, int Q>
inline void FrequencyKernels::correct_t(detail::Workspace<cd>& ws, int j, const Eigen::MatrixXcd& Wc,
                                        Eigen::VectorXd& rgc) const {
  using D = batch::FrequencyDirection<N, R, Q>;
  constexpr int D2 = D::D2, NE = D::NE, G = D::G;
  const int g = block_group_[j], b = batch_of_[g];
  const int lane = g - bstart_[b], end = lane_end(g);
  State<N, R, Q>& st = state<N, R, Q>(ws, b, static_cast<size_t>(block_pos_[j]));
  const FrequencyBlock& b0 = *blocks_[j];
  const bool gamma = b0.gamma();
  lanes::CMat<N, N> W;
  W.set_zero();
  for (int c = 0; c < N; ++c)
    for (int r = 0; r < N; ++r)
      for (int l = lane; l < end; ++l) {
        W(r, c).re[l] = Wc(r, c).real();
        W(r, c).im[l] = Wc(r, c).imag();
        st.W(r, c).re[l] += Wc(r, c).real();
        st.W(r, c).im[l] += Wc(r, c).imag();
      }
  V rgv[G] = {}, gl[NE] = {};
  const lanes::CMat<N, R>& K = data<N, R, Q>(b, static_cast<size_t>(block_pos_[j])).K;
  D::adjoint(W, K, b0.extras_list(), gamma, rgv, gl);
  if (b0.num_local() > 0) {
    D::subtract_local_from_sz(st.HllL, batch::unpacked(st.Sinv), batch::unpacked(st.Z), K, b0.extras_list(), gl, rgv);
    for (int s2 = 0; s2 < NE; ++s2)
      for (int l = lane; l < end; ++l) st.rl[s2][l] += gl[s2][l];
  }
  const int gdim = D2 + (gamma ? 1 : 0);
  rgc.resize(gdim);
  for (int t = 0; t < gdim; ++t) rgc(t) = rgv[t][lane];
}

void FrequencyKernels::keep_direction(detail::Workspace<cd>& ws, std::vector<double>& buf, bool save,
                                      int threads) const {
  buf.resize(dir_size_);
  each_batch_parallel(threads, 16, [&](int b, auto n, auto r, auto q) {
    constexpr int N = decltype(n)::value, R = decltype(r)::value, Q = decltype(q)::value;
    using St = State<N, R, Q>;
    double* at = buf.data() + dir_off_[b];
    for (size_t p = 0; p < groups_[bstart_[b]].size(); ++p) {
      St& st = state<N, R, Q>(ws, b, p);
      auto copy = [&](auto& field) {
        const std::size_t bytes = sizeof field;
        if (save) std::memcpy(at, static_cast<const void*>(&field), bytes);
        else std::memcpy(static_cast<void*>(&field), at, bytes);
        at += bytes / sizeof(double);
      };
      copy(st.dS);
      copy(st.dZ);
      if (blocks_[groups_[bstart_[b]][p]]->num_local() > 0) copy(st.dl);
    }
  });
}

void FrequencyKernels::read_local(const detail::Workspace<cd>& ws, int j, Eigen::VectorXd& l) const {
  l.resize(blocks_[j]->num_local());
  with_block_state(ws, j, [&](const auto& st, int lane, int) {
    for (Eigen::Index s = 0; s < l.size(); ++s) l(s) = st.l[s][lane];
  });
}

void FrequencyKernels::write_local(detail::Workspace<cd>& ws, int j, const Eigen::VectorXd& l) const {
  with_block_state(ws, j, [&](auto& st, int lane, int end) {
    for (Eigen::Index s = 0; s < l.size(); ++s)
      for (int ln = lane; ln < end; ++ln) st.l[s][ln] = l(s);
  });
}

void FrequencyKernels::layout(int threads) {
  const int ng = static_cast<int>(groups_.size());
  const int nbatch = static_cast<int>(shape_.size());
  state_off_.assign(nbatch, kNone);
  data_off_.assign(nbatch, kNone);
  dir_off_.assign(nbatch, 0);
  size_t soff = 0, doff = 0, dsize = 0;
  for (int b = 0; b < nbatch; ++b) {
    dispatch_code(shape_[b], [&](auto n, auto r, auto q) {
      constexpr int N = decltype(n)::value, R = decltype(r)::value, Q = decltype(q)::value;
      const size_t np = groups_[bstart_[b]].size();
      state_off_[b] = soff;
      data_off_[b] = doff;
      soff += np * sizeof(State<N, R, Q>) / sizeof(double);
      dir_off_[b] = dsize;
      for (size_t p = 0; p < np; ++p)
        dsize += (2 * sizeof(batch::HMat<N>) + (blocks_[groups_[bstart_[b]][p]]->num_local() > 0 ? sizeof(State<N, R, Q>::dl) : 0)) /
                 sizeof(double);
      doff += np * sizeof(Data<N, R, Q>) / sizeof(double);
    });
  }
  state_size_ = soff;
  dir_size_ = dsize;
  data_.reserve(std::max<size_t>(doff, 1));
  block_group_.assign(blocks_.size(), 0);
  block_pos_.assign(blocks_.size(), 0);
  for (int g = 0; g < ng; ++g)
    for (size_t p = 0; p < groups_[g].size(); ++p) {
      block_group_[groups_[g][p]] = g;
      block_pos_[groups_[g][p]] = static_cast<int>(p);
    }
  // The constant data in lanes, in parallel (10 MB at the paper's size: the first touch of a
  // fresh buffer's pages was most of the kernels' set-up).
  each_batch_parallel(threads, 32, [&](int b, auto n, auto r, auto q) {
    constexpr int N = decltype(n)::value, R = decltype(r)::value, Q = decltype(q)::value;
    using Dt = Data<N, R, Q>;
    const int g0 = bstart_[b], count = bstart_[b + 1] - g0;
    for (size_t p = 0; p < groups_[g0].size(); ++p) {
      Dt& d = const_cast<Dt&>(data<N, R, Q>(b, p));
      gather_at(d.K, g0, count, p, [&](int j) { return blocks_[j]->K_data(); });
      if (blocks_[groups_[g0][p]]->num_local() > 0)
        gather_real(d.cost, Dt::NE, g0, count, p, [&](int j) { return blocks_[j]->local_cost().data(); });
      else
        std::fill(std::begin(d.cost), std::end(d.cost), V{});  // (a reused buffer holds another problem's)
    }
  });
}

int FrequencyKernels::classify(int g0, int count) const {
  std::vector<int> gs(static_cast<size_t>(count));
  for (int l = 0; l < count; ++l) gs[static_cast<size_t>(l)] = g0 + l;
  return classify_groups(gs);
}

int FrequencyKernels::classify_groups(const std::vector<int>& gs) const {
  const std::vector<int>& first = groups_[gs[0]];
  if (first.empty()) return 0;
  const FrequencyBlock& b0 = *blocks_[first[0]];
  const int code = b0.size() * 100 + b0.rows() * 10 + b0.cols();
  if (code != 663 && code != 221 && code != 321 && code != 421) return 0;
  const int nz = b0.size() - b0.cols();
  for (int g : gs) {
    if (groups_[g].size() != first.size()) return 0;
    for (size_t p = 0; p < first.size(); ++p) {
      const FrequencyBlock& a = *blocks_[first[p]];
      const FrequencyBlock& b = *blocks_[groups_[g][p]];
      if (b.size() != b0.size() || b.rows() != b0.rows() || b.cols() != b0.cols() ||
          b.num_local() != a.num_local() || b.gamma() != a.gamma() || (b.num_local() != 0 && b.num_local() != nz * nz))
        return 0;
    }
  }
  return code;
}

}  // namespace fdtune::sdp::detail
