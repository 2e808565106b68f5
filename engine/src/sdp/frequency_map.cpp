// The structured mode's coordinate maps (frequency_map.h).
#include "frequency_map.h"

#include <Eigen/SVD>

#include <algorithm>
#include <type_traits>

namespace fdtune::sdp::detail {

FrequencyMap::FrequencyMap(const FrequencyLmiProblem& p) : p_(p) {
  r_ = p.nu + p.ny;
  q_ = p.ny;
  gamma_ = p.minimize_gamma;
  int off = 0;
  for (int b = 0; b < q_; ++b) {
    off_.push_back(off);
    off += r_ * p.column_params[b];
  }
  ntheta_ = off + (gamma_ ? 1 : 0);
  gdim_ = 2 * r_ * q_ + (gamma_ ? 1 : 0);
  int g = 0;
  for (const auto& pt : p.points) {
    first_.push_back(g);
    g += static_cast<int>(pt.samples.size());
  }
  ngroups_ = g;
  build_units();
}

void FrequencyMap::forward(const Eigen::VectorXd& x, bool, std::vector<Eigen::VectorXd>& u, int threads) const {
  using lanes::V;
  constexpr int L = lanes::kLanes;
  u.resize(ngroups_);
  std::vector<double> tt;
  lift_params(x, tt);
  detail::parallel_for(static_cast<int>(chunks_.size()), threads, [&](int c, int) {
    const Chunk& ch = chunks_[c];
    thread_local std::vector<V> out;
    out.resize(static_cast<size_t>(gdim_));
    for (int pi : chunk_points(c))
      for (int k0 = ch.k0; k0 < ch.k1; k0 += L) {
        const int count = std::min(L, ch.k1 - k0);
        forward_point(pi, k0, tt, out.data());
        if (gamma_) out[gamma_coord()] = lanes::splat(x(ntheta_ - 1));
        double* dst[L];
        for (int l = 0; l < count; ++l) {
          Eigen::VectorXd& uk = u[first_[pi] + k0 + l];
          uk.resize(gdim_);
          dst[l] = uk.data();
        }
        batch::scatter_rows(gdim_, dst, count, [&](int row) -> const V& { return out[static_cast<size_t>(row)]; });
      }
  });
}

void FrequencyMap::lift_params(const Eigen::VectorXd& x, std::vector<double>& tt) const {
  const int np = static_cast<int>(p_.points.size());
  tt.resize(static_cast<size_t>(np) * tsize_);
  for (int pi = 0; pi < np; ++pi)
    for (int b = 0; b < q_; ++b) {
      const Eigen::Map<const Eigen::MatrixXd> Th(x.data() + off_[b], r_, p_.column_params[b]);
      Eigen::Map<Eigen::MatrixXd>(tt.data() + pi * tsize_ + toff_[b], r_, p_.points[pi].lift[b].cols()).noalias() =
          Th * p_.points[pi].lift[b];
    }
}

void FrequencyMap::adjoint(const std::vector<Eigen::VectorXd>& gu, Eigen::VectorXd& g, int threads) const {
  constexpr int L = lanes::kLanes;
  adjoint_lanes(
      [&](int pi, int k0, lanes::V* gv) {
        const int count = std::min(L, static_cast<int>(p_.points[pi].samples.size()) - k0);
        const double* src[L];
        for (int l = 0; l < L; ++l) src[l] = gu[first_[pi] + k0 + std::min(l, count - 1)].data();
        batch::gather_rows(gdim_, src, [&](int row) -> lanes::V& { return gv[row]; });
      },
      g, threads);
}

void FrequencyMap::adjoint_lanes(const std::function<void(int, int, lanes::V*)>& src, Eigen::VectorXd& g,
                                 int threads) const {
  using lanes::V;
  constexpr int L = lanes::kLanes;
  const int nc = static_cast<int>(chunks_.size());
  std::vector<double> gt(partials_size(), 0.0), ggam(static_cast<size_t>(nc), 0.0);
  detail::parallel_for(nc, threads, [&](int c, int) {
    const Chunk& ch = chunks_[c];
    thread_local std::vector<V> in, acc;
    in.resize(static_cast<size_t>(gdim_));
    acc.resize(static_cast<size_t>(tsize_));
    for (int pi : chunk_points(c)) {
      std::fill(acc.begin(), acc.end(), V{});
      V gam{};
      for (int k0 = ch.k0; k0 < ch.k1; k0 += L) {
        const int count = std::min(L, ch.k1 - k0);
        src(pi, k0, in.data());
        adjoint_batch(c, k0, count, in.data(), acc.data());
        if (gamma_) {
          V gv = in[static_cast<size_t>(gamma_coord())];
          for (int l = count; l < L; ++l) gv[l] = 0;
          gam += gv;
        }
      }
      adjoint_partial(acc.data(), gt.data() + partial_offset(c, pi));
      if (gamma_)
        for (int l = 0; l < L; ++l) ggam[c] += gam[l];
    }
  });
  adjoint_finish(gt, g);
  if (gamma_)
    for (int c = 0; c < nc; ++c) g(ntheta_ - 1) += ggam[c];
}

void FrequencyMap::adjoint_finish(const std::vector<double>& gt, Eigen::VectorXd& g) const {
  const int np = static_cast<int>(p_.points.size()), nc = static_cast<int>(chunks_.size());
  g = Eigen::VectorXd::Zero(ntheta_);
  Eigen::MatrixXd G;
  for (int pi = 0; pi < np; ++pi)
    for (int b = 0; b < q_; ++b) {
      const Eigen::Index e = p_.points[pi].lift[b].cols();
      G.setZero(r_, e);
      for (int c = 0; c < nc; ++c)
        if (chunks_[c].cls == point_class_[pi])
          G += Eigen::Map<const Eigen::MatrixXd>(gt.data() + partial_offset(c, pi) + toff_[b], r_, e);
      Eigen::Map<Eigen::MatrixXd>(g.data() + off_[b], r_, p_.column_params[b]).noalias() += G * p_.points[pi].lift[b].transpose();
    }
}

void FrequencyMap::hessian(const std::vector<Eigen::MatrixXd>& Hu, Eigen::MatrixXd& H, int threads) const {
  // Pass 1, over (class, frequency chunk): the moment sums Hm of every unit of the class,
  // frequency by frequency. The class's distinct point weights w_d (the units' coefficient
  // columns; 4 for affine LPV) give full weighted sums A_d = Σ_p w_d(p) H_pk, contiguous
  // (vectorised) axpys that read each Hk once; the units copy their entries out of them.
  // Pass 2 (hessian_from_moments), over units: C = Hm Gm per moment pair (moment_product).
  const int nchunks = static_cast<int>(chunks_.size());
  detail::parallel_for(nchunks, threads, [&](int chunk, int) {
    const Chunk& ch = chunks_[chunk];
    const ClassUnits& cl = classes_[ch.cls];
    const Unit& u0 = units_[cl.first];
    const int nd = static_cast<int>(cl.weights.cols());
    const int ld = static_cast<int>(Hu[first_[u0.points[0]]].rows());
    const size_t hsz = static_cast<size_t>(ld) * ld;
    thread_local std::vector<double> acc;
    acc.resize(hsz * nd);
    for (int k = ch.k0; k < ch.k1; ++k) {
      std::fill(acc.begin(), acc.end(), 0.0);
      for (size_t gp = 0; gp < u0.points.size(); ++gp) {
        const double* h = Hu[first_[u0.points[gp]] + k].data();
        for (int d = 0; d < nd; ++d) {
          const double w = cl.weights(static_cast<Eigen::Index>(gp), d);
          double* a = acc.data() + hsz * d;
          for (size_t t = 0; t < hsz; ++t) a[t] += w * h[t];
        }
      }
      store_moments(chunk, k, acc.data(), ld);
    }
  });
  hessian_from_moments(&Hu, H, threads);
}

void FrequencyMap::store_moments(int c, int k, const double* a, int ld) const {
  const int rq = r_ * q_;
  const size_t hsz = static_cast<size_t>(ld) * ld;
  const ClassUnits& cl = classes_[chunks_[c].cls];
  for (int ui = 0; ui < cl.count; ++ui) {
    const Unit& un = units_[cl.first + ui];
    for (size_t mn = 0; mn < un.Hm.size(); ++mn) {
      if (un.same_as[mn] != static_cast<int>(mn)) continue;
      const double* ad = a + hsz * static_cast<size_t>(un.weight_col[mn]);
      for (int ss = 0; ss < 4; ++ss) {
        const int s = ss / 2, s2 = ss % 2;
        double* out = un.Hm[mn].col(4 * k + ss).data();
        for (int i2 = 0; i2 < r_; ++i2) {
          const double* src = ad + (s * rq + r_ * un.b) + static_cast<size_t>(ld) * (s2 * rq + i2 + r_ * un.b2);
          if (r_ == 6)  // (3×3 plants: an inline copy; std::copy_n calls memmove for these 48 bytes)
            Eigen::Map<Eigen::Matrix<double, 6, 1>>(out + r_ * i2) = Eigen::Map<const Eigen::Matrix<double, 6, 1>>(src);
          else
            std::copy_n(src, r_, out + r_ * i2);
        }
      }
    }
  }
}

void FrequencyMap::hessian_from_moments(const std::vector<Eigen::MatrixXd>* Hu, Eigen::MatrixXd& H, int threads) const {
  const int rq = r_ * q_;
  const int nunits = static_cast<int>(units_.size());
  const int np = static_cast<int>(p_.points.size());
  std::vector<Eigen::VectorXd> gam(gamma_ ? np : 0);
  detail::parallel_for(nunits + (gamma_ ? np : 0), threads, [&](int unit, int) {
    if (unit >= nunits) {
      const int pi = unit - nunits;
      const int K = static_cast<int>(p_.points[pi].samples.size());
      Eigen::VectorXd row = Eigen::VectorXd::Zero(ntheta_);  // Σ_k Hk[γ, ·] P_k
      for (int b = 0; b < q_; ++b) {
        const int d = p_.column_params[b];
        Eigen::MatrixXd Gre(r_, K), Gim(r_, K);
        for (int k = 0; k < K; ++k)
          for (int i = 0; i < r_; ++i) {
            Gre(i, k) = (*Hu)[first_[pi] + k](gamma_coord(), i + r_ * b);
            Gim(i, k) = (*Hu)[first_[pi] + k](gamma_coord(), rq + i + r_ * b);
          }
        Eigen::Map<Eigen::MatrixXd> T(row.data() + off_[b], r_, d);
        const BasisValues& bv = basis_[point_class_[static_cast<size_t>(pi)]];  // Re a_kb = lift Re β_kb
        T.noalias() += (Gre * bv.re[b].topRows(K) + Gim * bv.im[b].topRows(K)) * p_.points[pi].lift[b].transpose();
      }
      for (int k = 0; k < K; ++k) row(ntheta_ - 1) += (*Hu)[first_[pi] + k](gamma_coord(), gamma_coord());
      gam[pi] = row;
      return;
    }
    const Unit& un = units_[unit];
    for (size_t mn = 0; mn < un.C.size(); ++mn)
      if (un.same_as[mn] == static_cast<int>(mn)) moment_product(un, un.Hm[mn], un.C[mn]);  // (i,i') × (c,c')
    // The unit's blocks D(i, i2) = Σ_mn Λ1_m C_mn(i, i2) Λ2_n^T (d1 × d2 each), side by side in un.D.
    const int e1 = static_cast<int>(un.Lam1[0].cols()), e2 = static_cast<int>(un.Lam2[0].cols());
    const int d1 = static_cast<int>(un.Lam1[0].rows()), d2 = static_cast<int>(un.Lam2[0].rows());
    const int n2 = static_cast<int>(un.Lam2.size());
    un.D.setZero(d1, d2 * r_ * r_);
    Eigen::MatrixXd T;
    for (int i2 = 0; i2 < r_; ++i2)
      for (int i = 0; i < r_; ++i) {
        auto D = un.D.middleCols(d2 * (i + r_ * i2), d2);
        for (int mn = 0; mn < static_cast<int>(un.C.size()); ++mn) {
          const Eigen::MatrixXd& Cu = un.C[un.same_as[mn]];
          const Eigen::Map<const Eigen::MatrixXd, 0, Eigen::InnerStride<>> Cm(Cu.data() + i + r_ * i2, e1, e2,
                                                                            Eigen::InnerStride<>(Cu.rows()));
          T.noalias() = un.Lam1[mn / n2] * Cm;
          D.noalias() += T * un.Lam2[mn % n2].transpose();  // d1 × d2
        }
      }
  });
  H = Eigen::MatrixXd::Zero(ntheta_, ntheta_);
  for (int unit = 0; unit < nunits; ++unit) {  // (in unit order: units of several classes share entries)
    const Unit& un = units_[unit];
    const int d1 = static_cast<int>(un.Lam1[0].rows()), d2 = static_cast<int>(un.Lam2[0].rows());
    for (int i2 = 0; i2 < r_; ++i2)
      for (int i = 0; i < r_; ++i) {
        const auto D = un.D.middleCols(d2 * (i + r_ * i2), d2);
        for (int c2 = 0; c2 < d2; ++c2)
          for (int c = 0; c < d1; ++c) {
            const int ta = off_[un.b] + i + r_ * c, tb = off_[un.b2] + i2 + r_ * c2;
            H(ta, tb) += D(c, c2);
            if (un.b != un.b2) H(tb, ta) += D(c, c2);
          }
      }
  }
  if (gamma_) {
    for (int pi = 0; pi < np; ++pi) {
      H.row(ntheta_ - 1) += gam[pi].transpose();
      H.col(ntheta_ - 1).head(ntheta_ - 1) += gam[pi].head(ntheta_ - 1);
    }
  }
}

void FrequencyMap::moment_product(const Unit& un, const Eigen::MatrixXd& Hm, Eigen::MatrixXd& C) const {
  const int e1 = un.e1, e2 = un.e2;
  if (un.b1s.empty()) {
    C.noalias() = Hm * un.Gm;
    return;
  }
  const int rr = static_cast<int>(Hm.rows()), K = static_cast<int>(Hm.cols()) / 4;
  thread_local std::vector<lanes::V> acc;
  acc.assign(static_cast<size_t>(rr) * static_cast<size_t>(e1), lanes::V{});
  dispatch_e1(e1, [&](auto e1c) {
    constexpr int E1 = decltype(e1c)::value;
    constexpr int kTile = 3, kFreqs = 32;  // rows per register tile (3 × E1 ≤ 24 accumulators); frequencies per L1 block
    for (int k0 = 0; k0 < K; k0 += kFreqs) {
      const int k1 = std::min(K, k0 + kFreqs);
      int i0 = 0;
      for (; i0 + kTile <= rr; i0 += kTile) moment_tile<kTile, E1>(Hm.data(), rr, i0, k0, k1, un.b1s.data(), un.b2v.data(), acc.data());
      for (; i0 < rr; ++i0) moment_tile<1, E1>(Hm.data(), rr, i0, k0, k1, un.b1s.data(), un.b2v.data(), acc.data());
    }
  });
  C.resize(rr, e1 * e2);
  for (int c2 = 0; c2 < e2; ++c2)
    for (int c = 0; c < e1; ++c)
      for (int i = 0; i < rr; ++i) C(i, c + e1 * c2) = acc[static_cast<size_t>(i) * static_cast<size_t>(e1) + static_cast<size_t>(c)][c2];
}

template <int TI, int E1>
inline void FrequencyMap::moment_tile(const double* hm, int rr, int i0, int k0, int k1, const double* b1s,
                                      const lanes::V* b2v, lanes::V* acc) {
  using V = lanes::V;
  V a[TI][E1];
  for (int t = 0; t < TI; ++t)
    for (int c = 0; c < E1; ++c) a[t][c] = acc[(i0 + t) * E1 + c];
  for (int k = k0; k < k1; ++k) {
    const V u0 = b2v[2 * k], u1 = b2v[2 * k + 1];
    for (int s = 0; s < 2; ++s) {
      const double* h = hm + static_cast<size_t>(4 * k + 2 * s) * static_cast<size_t>(rr) + i0;
      V t[TI];
      for (int q = 0; q < TI; ++q) t[q] = lanes::splat(h[q]) * u0 + lanes::splat(h[rr + q]) * u1;
      const double* bb = b1s + (2 * k + s) * E1;
      for (int c = 0; c < E1; ++c) {
        const V bc = lanes::splat(bb[c]);
        for (int q = 0; q < TI; ++q) a[q][c] += bc * t[q];
      }
    }
  }
  for (int t = 0; t < TI; ++t)
    for (int c = 0; c < E1; ++c) acc[(i0 + t) * E1 + c] = a[t][c];
}

void FrequencyMap::lift_basis(const std::vector<int>& pts, int b, std::vector<Eigen::MatrixXd>& Lam,
                              Eigen::MatrixXd& w) const {
  const Eigen::MatrixXd& L0 = p_.points[pts[0]].lift[b];
  Eigen::MatrixXd V(L0.size(), static_cast<Eigen::Index>(pts.size()));
  for (size_t j = 0; j < pts.size(); ++j) V.col(j) = p_.points[pts[j]].lift[b].reshaped();
  Eigen::JacobiSVD<Eigen::MatrixXd> svd(V, Eigen::ComputeThinU | Eigen::ComputeThinV);
  const Eigen::VectorXd& sv = svd.singularValues();
  int rank = 0;
  while (rank < sv.size() && sv(rank) > 1e-13 * std::max(1.0, sv(0))) ++rank;
  rank = std::max(rank, 1);
  Lam.clear();
  for (int m = 0; m < rank; ++m)
    Lam.push_back((svd.matrixU().col(m) * sv(m)).reshaped(L0.rows(), L0.cols()));
  w = svd.matrixV().leftCols(rank);
}

void FrequencyMap::build_units() {
  // Points with the same number of samples and identical basis values share units.
  std::vector<std::vector<int>> classes;
  for (int pi = 0; pi < static_cast<int>(p_.points.size()); ++pi) {
    bool placed = false;
    for (auto& cl : classes) {
      const auto& a = p_.points[cl[0]];
      const auto& c = p_.points[pi];
      bool same = a.samples.size() == c.samples.size();
      for (int b = 0; same && b < q_; ++b)
        same = a.basis[b].rows() == c.basis[b].rows() && a.basis[b].cols() == c.basis[b].cols() &&
               a.basis[b] == c.basis[b] && a.lift[b].rows() == c.lift[b].rows() &&
               a.lift[b].cols() == c.lift[b].cols();
      if (same) {
        cl.push_back(pi);
        placed = true;
        break;
      }
    }
    if (!placed) classes.push_back({pi});
  }
  toff_.clear();
  tsize_ = 0;
  for (int b = 0; b < q_; ++b) {
    int e = 0;  // (the largest e_b of the points: a point's T_pb are stored with this stride)
    for (const auto& pt : p_.points) e = std::max(e, static_cast<int>(pt.basis[b].cols()));
    toff_.push_back(tsize_);
    tsize_ += e * r_;
  }
  point_class_.assign(p_.points.size(), 0);
  for (const auto& cl : classes) {
    const int cls = static_cast<int>(classes_.size());
    for (int pi : cl) point_class_[static_cast<size_t>(pi)] = cls;
    classes_.push_back({static_cast<int>(units_.size()), 0, {}});
    BasisValues bv;
    for (int b = 0; b < q_; ++b) {
      const Eigen::MatrixXcd& B = p_.points[cl[0]].basis[b];
      const Eigen::Index K = B.rows(), Kp = (K + lanes::kLanes - 1) / lanes::kLanes * lanes::kLanes;
      Eigen::MatrixXd re(Kp, B.cols()), im(Kp, B.cols());
      for (Eigen::Index k = 0; k < Kp; ++k) {
        const Eigen::Index ks = std::min(k, K - 1);
        re.row(k) = B.row(ks).real();
        im.row(k) = B.row(ks).imag();
      }
      bv.re.push_back(std::move(re));
      bv.im.push_back(std::move(im));
    }
    basis_.push_back(std::move(bv));
    const int Kc = static_cast<int>(p_.points[cl[0]].samples.size());
    constexpr int kFrequencies = 32;  // per chunk (fixed: the decomposition does not depend on threads)
    for (int k0 = 0; k0 < Kc; k0 += kFrequencies) chunks_.push_back({cls, k0, std::min(Kc, k0 + kFrequencies)});
    std::vector<std::vector<Eigen::MatrixXd>> lam(q_);
    std::vector<Eigen::MatrixXd> wts(q_);
    for (int b = 0; b < q_; ++b) lift_basis(cl, b, lam[b], wts[b]);
    std::vector<Eigen::VectorXd> distinct;  // the class's distinct point weights
    for (int b = 0; b < q_; ++b)
      for (int b2 = b; b2 < q_; ++b2) {
        Unit un;
        un.b = b;
        un.b2 = b2;
        un.points = cl;
        un.Lam1 = lam[b];
        un.Lam2 = lam[b2];
        const Eigen::MatrixXd& w1 = wts[b];
        const Eigen::MatrixXd& w2 = wts[b2];
        const int n1 = static_cast<int>(un.Lam1.size()), n2 = static_cast<int>(un.Lam2.size());
        for (int m = 0; m < n1; ++m)  // moment pair (m, n): its point weights w_pm w'_pn, stored once per class
          for (int n = 0; n < n2; ++n) {
            const Eigen::VectorXd w = w1.col(m).cwiseProduct(w2.col(n));
            size_t d = 0;
            while (d < distinct.size() && distinct[d] != w) ++d;
            if (d == distinct.size()) distinct.push_back(w);
            un.weight_col.push_back(static_cast<int>(d));
          }
        const auto& pt = p_.points[cl[0]];
        const Eigen::MatrixXcd& B1 = pt.basis[b];
        const Eigen::MatrixXcd& B2 = pt.basis[b2];
        const int K = static_cast<int>(pt.samples.size());
        const int e1 = static_cast<int>(B1.cols()), e2 = static_cast<int>(B2.cols());
        un.e1 = e1;
        un.e2 = e2;
        if (e1 <= lanes::kLanes && e2 <= lanes::kLanes) {
          un.b1s.resize(static_cast<size_t>(2 * K * e1));
          un.b2v.assign(static_cast<size_t>(2 * K), lanes::V{});
          for (int k = 0; k < K; ++k)
            for (int s = 0; s < 2; ++s) {
              for (int c = 0; c < e1; ++c) un.b1s[static_cast<size_t>((2 * k + s) * e1 + c)] = s == 0 ? B1(k, c).real() : B1(k, c).imag();
              for (int c2 = 0; c2 < e2; ++c2) un.b2v[static_cast<size_t>(2 * k + s)][c2] = s == 0 ? B2(k, c2).real() : B2(k, c2).imag();
            }
        } else {  // (the GEMM's operand, only for the shapes moment_product does not tile)
          un.Gm.resize(4 * K, e1 * e2);
          for (int k = 0; k < K; ++k)
            for (int s = 0; s < 2; ++s)
              for (int s2 = 0; s2 < 2; ++s2)
                for (int c2 = 0; c2 < e2; ++c2) {
                  const double v2 = s2 == 0 ? B2(k, c2).real() : B2(k, c2).imag();
                  for (int c = 0; c < e1; ++c) {
                    const double v1 = s == 0 ? B1(k, c).real() : B1(k, c).imag();
                    un.Gm(4 * k + 2 * s + s2, c + e1 * c2) = v1 * v2;
                  }
                }
        }
        un.Hm.resize(n1 * n2);
        un.C.resize(n1 * n2);
        for (int mn = 0; mn < n1 * n2; ++mn) {
          int first = 0;
          while (un.weight_col[first] != un.weight_col[mn]) ++first;
          un.same_as.push_back(first);
          if (first == mn) un.Hm[mn].resize(r_ * r_, 4 * K);  // transposed: contiguous writes
        }
        units_.push_back(std::move(un));
        ++classes_.back().count;
      }
    ClassUnits& cu = classes_.back();
    cu.weights.resize(static_cast<Eigen::Index>(cl.size()), static_cast<Eigen::Index>(distinct.size()));
    for (size_t d = 0; d < distinct.size(); ++d) cu.weights.col(static_cast<Eigen::Index>(d)) = distinct[d];
  }
}

NullSpaceMap::NullSpaceMap(const CoordinateMap& inner, Eigen::MatrixXd N, Eigen::VectorXd xp)
    : in_(inner), N_(std::move(N)), xp_(std::move(xp)) {
  // N's unit columns (parameters no equality touches keep their coordinate: a column e_i) and
  // the rest, with the rows where the rest is nonzero.
  std::vector<char> row_used(static_cast<size_t>(N_.rows()), 0);
  for (Eigen::Index c = 0; c < N_.cols(); ++c) {
    Eigen::Index nz = 0, at = -1;
    for (Eigen::Index r = 0; r < N_.rows(); ++r)
      if (N_(r, c) != 0) {
        ++nz;
        at = r;
      }
    if (nz == 1 && N_(at, c) == 1.0) {
      unit_cols_.push_back(static_cast<int>(c));
      unit_rows_.push_back(static_cast<int>(at));
    } else {
      dense_cols_.push_back(static_cast<int>(c));
      for (Eigen::Index r = 0; r < N_.rows(); ++r)
        if (N_(r, c) != 0) row_used[static_cast<size_t>(r)] = 1;
    }
  }
  for (Eigen::Index r = 0; r < N_.rows(); ++r)
    if (row_used[static_cast<size_t>(r)]) dense_rows_.push_back(static_cast<int>(r));
  Nd_ = N_(dense_rows_, dense_cols_);
}

void NullSpaceMap::forward(const Eigen::VectorXd& z, bool with_offset, std::vector<Eigen::VectorXd>& u,
                           int threads) const {
  Eigen::VectorXd x;
  shared_forward(z, with_offset, x);
  in_.forward(x, with_offset, u, threads);
}

void NullSpaceMap::adjoint(const std::vector<Eigen::VectorXd>& gu, Eigen::VectorXd& g, int threads) const {
  Eigen::VectorXd gx;
  in_.adjoint(gu, gx, threads);
  shared_adjoint(gx, g);
}

void NullSpaceMap::hessian(const std::vector<Eigen::MatrixXd>& Hu, Eigen::MatrixXd& H, int threads) const {
  Eigen::MatrixXd Hx;
  in_.hessian(Hu, Hx, threads);
  reduce(Hx, H, threads);
}

void NullSpaceMap::reduce(const Eigen::MatrixXd& Hx, Eigen::MatrixXd& H, int threads) const {
  const Eigen::Index n = N_.cols(), nd = static_cast<Eigen::Index>(dense_cols_.size());
  constexpr int kParts = 8;
  Eigen::MatrixXd HN(Hx.rows(), n);  // Hx N
  H.resize(n, n);
  const Eigen::MatrixXd HxS = Hx(Eigen::all, dense_rows_);
  for (size_t t = 0; t < unit_cols_.size(); ++t) HN.col(unit_cols_[t]) = Hx.col(unit_rows_[t]);
  Eigen::MatrixXd HNd(Hx.rows(), nd), NdHN(nd, n);
  const Eigen::Index w = (std::max(nd, n) + kParts - 1) / kParts;
  detail::parallel_for(kParts, threads, [&](int part, int) {
    const Eigen::Index c0 = std::min<Eigen::Index>(nd, part * w), c1 = std::min<Eigen::Index>(nd, c0 + w);
    if (c1 > c0) HNd.middleCols(c0, c1 - c0).noalias() = HxS * Nd_.middleCols(c0, c1 - c0);
  });
  for (Eigen::Index t = 0; t < nd; ++t) HN.col(dense_cols_[t]) = HNd.col(t);
  const Eigen::MatrixXd HNS = HN(dense_rows_, Eigen::all);
  detail::parallel_for(kParts, threads, [&](int part, int) {
    const Eigen::Index c0 = std::min<Eigen::Index>(n, part * w), c1 = std::min<Eigen::Index>(n, c0 + w);
    if (c1 > c0) NdHN.middleCols(c0, c1 - c0).noalias() = Nd_.transpose() * HNS.middleCols(c0, c1 - c0);
  });
  for (size_t t = 0; t < unit_cols_.size(); ++t) H.row(unit_cols_[t]) = HN.row(unit_rows_[t]);
  for (Eigen::Index t = 0; t < nd; ++t) H.row(dense_cols_[t]) = NdHN.row(t);
}

}  // namespace fdtune::sdp::detail
