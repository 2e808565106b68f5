// The frequency block's value, adjoint and HKM Schur pieces, with the common shapes as
// fixed-size Eigen matrices.
#include "frequency_block.h"

#include <vector>

namespace fdtune::sdp::detail {

std::unique_ptr<const batch::Extras> FrequencyBlock::make_extras(LmiKind kind, int nz, bool gamma) {
  auto ex = std::make_unique<batch::Extras>();
  if (kind == LmiKind::H2) {
    for (int a = 0; a < nz; ++a) ex->push_back({{a, a, cd(1)}});
    for (int a = 0; a < nz; ++a)
      for (int c = a + 1; c < nz; ++c) ex->push_back({{c, a, cd(1)}, {a, c, cd(1)}});
    for (int a = 0; a < nz; ++a)
      for (int c = a + 1; c < nz; ++c) ex->push_back({{c, a, cd(0, -1)}, {a, c, cd(0, 1)}});
  } else if (gamma) {
    std::vector<Nonzero> diag;
    for (int a = 0; a < nz; ++a) diag.push_back({a, a, cd(1)});
    ex->push_back(diag);
  }
  return ex;
}

FrequencyBlock::FrequencyBlock(const LmiBlock& b, int r, int q, bool gamma, int gamma_coord,
                               const batch::Extras& extras, cd* f0)
    : nz_(b.nz), q_(q), r_(r), n_(b.nz + q), K_(b.K.data()), F0_(f0), gamma_(gamma), gcoord_(gamma_coord),
      nonzeros_(extras) {
  Eigen::Map<Eigen::MatrixXcd> F0(f0, n_, n_);
  F0 = b.F0;
  if (b.kind == LmiKind::H2) {
    nl_ = nz_ * nz_;
    cost_ = Eigen::VectorXd::Zero(nl_);
    cost_.head(nz_).setConstant(b.weight);
  } else if (!gamma_) {
    F0.topLeftCorner(nz_, nz_) += Eigen::MatrixXcd::Identity(nz_, nz_);
  }
}

void FrequencyBlock::value(const Eigen::VectorXd& u, const Eigen::VectorXd& l, Eigen::MatrixXcd& F) const {
  apply(u, l, F);
  F += Eigen::Map<const Eigen::MatrixXcd>(F0_, n_, n_);
}

void FrequencyBlock::apply(const Eigen::VectorXd& du, const Eigen::VectorXd& dl, Eigen::MatrixXcd& dF) const {
  with_dims([&](auto n, auto r, auto q) { apply_t<decltype(n)::value, decltype(r)::value, decltype(q)::value>(du, dl, dF); });
}

void FrequencyBlock::adjoint(const Eigen::MatrixXcd& W, Eigen::VectorXd& gu, Eigen::VectorXd& gl) const {
  with_dims([&](auto n, auto r, auto q) { adjoint_t<decltype(n)::value, decltype(r)::value, decltype(q)::value>(W, gu, gl); });
}

void FrequencyBlock::schur(const Eigen::MatrixXcd& Sinv, const Eigen::MatrixXcd& Z, Eigen::MatrixXd& Huu,
                           Eigen::MatrixXd& Hul, Eigen::MatrixXd& Hll) const {
  with_dims([&](auto n, auto r, auto q) {
    schur_t<decltype(n)::value, decltype(r)::value, decltype(q)::value>(Sinv, Z, Huu, Hul, Hll);
  });
}

template <int N, int R, int Q>
inline void FrequencyBlock::apply_t(const Eigen::VectorXd& du, const Eigen::VectorXd& dl, Eigen::MatrixXcd& dF) const {
  CM<R, Q> U(r_, q_);
  const int rq = r_ * q_;
  for (int b = 0; b < q_; ++b)
    for (int i = 0; i < r_; ++i) U(i, b) = cd(du(i + r_ * b), du(rq + i + r_ * b));
  const CM<N, Q> L = Kmap<N, R>() * U;  // n × q
  CM<N, N> F = CM<N, N>::Zero(n_, n_);
  F.template rightCols<Q>(q_) = L;
  F.template bottomRows<Q>(q_) += L.adjoint();
  for (int s = 0; s < extras(); ++s) {
    const double v = extra_value(s, du, dl);
    for (const Nonzero& e : nonzeros_[s]) F(e.a, e.c) += v * e.g;
  }
  dF.resize(n_, n_);
  Eigen::Map<CM<N, N>>(dF.data(), n_, n_) = F;
}

template <int N, int R, int Q>
inline void FrequencyBlock::adjoint_t(const Eigen::MatrixXcd& Wd, Eigen::VectorXd& gu, Eigen::VectorXd& gl) const {
  // Re tr(E W) only sees the Hermitian part of W: bottom rows and the top-left block of it.
  const auto W = sq<N>(Wd);
  CM<Q, N> Wq = W.template bottomRows<Q>(q_);
  Wq += W.template rightCols<Q>(q_).adjoint();
  const CM<Q, R> Mq = Wq * Kmap<N, R>();  // q × r, twice the Hermitian part's
  const int rq = r_ * q_;
  for (int b = 0; b < q_; ++b)
    for (int i = 0; i < r_; ++i) {
      gu(i + r_ * b) += Mq(b, i).real();
      gu(rq + i + r_ * b) -= Mq(b, i).imag();
    }
  gl.resize(nl_);
  for (int s = 0; s < extras(); ++s) {
    cd acc = 0;  // Σ G(a,c) Wh(c,a), Wh = (W + W^H)/2
    for (const Nonzero& e : nonzeros_[s]) acc += e.g * 0.5 * (W(e.c, e.a) + std::conj(W(e.a, e.c)));
    if (gamma_) {
      gu(gcoord_) += acc.real();
    } else {
      gl(s) = acc.real();
    }
  }
}

template <int N, int R, int Q>
inline void FrequencyBlock::schur_t(const Eigen::MatrixXcd& Sinvd, const Eigen::MatrixXcd& Zd, Eigen::MatrixXd& Huu,
                                    Eigen::MatrixXd& Hul, Eigen::MatrixXd& Hll) const {
  constexpr int NZ = (N == Eigen::Dynamic || Q == Eigen::Dynamic) ? Eigen::Dynamic : N - Q;
  const auto Sinv = sq<N>(Sinvd);
  const auto Z = sq<N>(Zd);
  const auto K = Kmap<N, R>();
  // TS = S^-1 K, TZ = Z K: their last q rows are P1 = E^T S^-1 K, P2 = E^T Z K (q × r), their
  // first nz rows the cross terms' (S^-1)_1: K and Z_1: K.
  const CM<N, R> TS = Sinv * K, TZ = Z * K;
  const CM<Q, R> P1 = TS.template bottomRows<Q>(q_);
  const CM<Q, R> P2 = TZ.template bottomRows<Q>(q_);
  const CM<Q, Q> R1 = Sinv.template bottomRightCorner<Q, Q>(q_, q_);
  const CM<Q, Q> R3 = Z.template bottomRightCorner<Q, Q>(q_, q_);
  const CM<R, R> R2 = K.adjoint() * TZ;  // r × r
  const CM<R, R> R4 = K.adjoint() * TS;
  // Complex coordinate t = (i, b) ↦ i + r b. With A(t,s) = P1(b,ii) P2(bb,i) + P1(bb,i) P2(b,ii)
  // (symmetric) and C(t,s) = R1(b,bb) R2(ii,i) + R3(b,bb) R4(ii,i) (Hermitian), the real
  // Hessian of (Re U, Im U) is [Re(A+C), -Im(A+C)^T; -Im(A+C), Re(C-A)] (blocks written per
  // column pair (b, bb) as outer products and scaled matrices).
  const int rq = r_ * q_;
  const CM<R, R> R2t = R2.transpose(), R4t = R4.transpose();
  for (int bb = 0; bb < q_; ++bb)
    for (int b = bb; b < q_; ++b) {
      const CM<R, R> Ab = P2.row(bb).transpose() * P1.row(b) + P1.row(bb).transpose() * P2.row(b);  // (i, ii)
      const CM<R, R> Cb = R1(b, bb) * R2t + R3(b, bb) * R4t;
      const CM<R, R> AC = Cb + Ab, CA = Cb - Ab;
      auto put = [&](int bt, int bs, const auto& ac, const auto& ca) {
        Huu.block(r_ * bt, r_ * bs, r_, r_) += ac.real();
        Huu.block(rq + r_ * bt, rq + r_ * bs, r_, r_) += ca.real();
        Huu.block(rq + r_ * bt, r_ * bs, r_, r_) -= ac.imag();
      };
      put(b, bb, AC, CA);
      if (b != bb) {  // A(s,t) = A(t,s), C(s,t) = conj C(t,s)
        const CM<R, R> At = Ab.transpose(), Ch = Cb.adjoint();
        put(bb, b, Ch + At, Ch - At);
      }
    }
  // Huu(Re_t, Im_s) = Huu(Im_s, Re_t).
  for (int j = 0; j < rq; ++j)  // disjoint blocks: no temporary
    for (int i = 0; i < rq; ++i) Huu(i, rq + j) = Huu(rq + j, i);
  const int ne = extras();
  if (ne == 0) {
    Hul.resize(Huu.rows(), 0);
    Hll.resize(0, 0);
    return;
  }
  // Cross terms with the top-left directions: Re tr(L_t V_s), V_s = S^-1 G_s Z + Z G_s S^-1.
  // Only rows nz.. of V_s matter; with G_s = Σ g e_a e_c^T (its few nonzeros),
  // V_s.bottomRows(q) K = Σ g (Sinv_21[:, a] (Z_1: K)[c, :] + Z_21[:, a] (Sinv_1: K)[c, :]).
  thread_local Eigen::MatrixXd cross, ee;
  cross.resize(2 * rq, ne);
  ee.resize(ne, ne);
  const CM<NZ, R> ZK = TZ.template topRows<NZ>(nz_);  // nz × r
  const CM<NZ, R> SK = TS.template topRows<NZ>(nz_);
  CM<Q, R> Mv(q_, r_);
  for (int s = 0; s < ne; ++s) {
    Mv.setZero();
    for (const Nonzero& nzv : nonzeros_[s]) {
      Mv.noalias() += nzv.g * (Sinv.template block<Q, 1>(nz_, nzv.a, q_, 1) * ZK.row(nzv.c));
      Mv.noalias() += nzv.g * (Z.template block<Q, 1>(nz_, nzv.a, q_, 1) * SK.row(nzv.c));
    }
    for (int b = 0; b < q_; ++b)
      for (int i = 0; i < r_; ++i) {
        cross(i + r_ * b, s) = Mv(b, i).real();
        cross(rq + i + r_ * b, s) = -Mv(b, i).imag();
      }
    // Re tr(G_s2 S11 G_s Z11) = Σ g2 g S11(c2, a) Z11(c, a2)
    for (int s2 = 0; s2 < ne; ++s2) {
      cd acc = 0;
      for (const Nonzero& x : nonzeros_[s])
        for (const Nonzero& y : nonzeros_[s2]) acc += y.g * x.g * Sinv(y.c, x.a) * Z(x.c, y.a);
      ee(s2, s) = acc.real();
    }
  }
  if (gamma_) {
    Huu.block(0, gcoord_, 2 * rq, 1) += cross;
    Huu.block(gcoord_, 0, 1, 2 * rq) += cross.transpose();
    Huu(gcoord_, gcoord_) += ee(0, 0);
    Hul.resize(Huu.rows(), 0);
    Hll.resize(0, 0);
  } else {
    Hul.setZero(Huu.rows(), ne);
    Hul.topRows(2 * rq) = cross;
    Hll.resize(ne, ne);
    for (int c = 0; c < ne; ++c)
      for (int a = 0; a < ne; ++a) Hll(a, c) = 0.5 * (ee(a, c) + ee(c, a));
  }
}

}  // namespace fdtune::sdp::detail
