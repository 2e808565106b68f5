#include "fdtune/engine/weights.h"

#include <nlohmann/json.hpp>

#include <cmath>
#include <numbers>
#include <set>
#include <string>

namespace fdtune {
namespace {

using nlohmann::json;
constexpr double kPi = std::numbers::pi;

std::string sub(const std::string& field, const std::string& key) { return field + "." + key; }

void check_keys(const json& spec, const std::string& field, const std::set<std::string>& allowed,
                const std::string& type) {
  for (auto it = spec.begin(); it != spec.end(); ++it)
    if (!allowed.count(it.key()))
      throw_invalid(sub(field, it.key()), "unknown key for a weight of type \"" + type + "\"");
}

double number(const json& spec, const std::string& field, const std::string& key) {
  if (!spec.contains(key)) throw_invalid(sub(field, key), "is required");
  const json& v = spec.at(key);
  if (!v.is_number()) throw_invalid(sub(field, key), "must be a number, got " + v.dump());
  const double x = v.get<double>();
  if (!std::isfinite(x)) throw_invalid(sub(field, key), "must be finite, got " + format_number(x));
  return x;
}

double positive(const json& spec, const std::string& field, const std::string& key) {
  const double x = number(spec, field, key);
  if (!(x > 0.0)) throw_invalid(sub(field, key), "must be positive, got " + format_number(x));
  return x;
}

double optional_number(const json& spec, const std::string& field, const std::string& key, double fallback) {
  return spec.contains(key) ? number(spec, field, key) : fallback;
}

bool optional_bool(const json& spec, const std::string& field, const std::string& key, bool fallback) {
  if (!spec.contains(key)) return fallback;
  const json& v = spec.at(key);
  if (!v.is_boolean()) throw_invalid(sub(field, key), "must be true or false, got " + v.dump());
  return v.get<bool>();
}

VectorXd coefficients(const json& spec, const std::string& field, const std::string& key) {
  if (!spec.contains(key)) throw_invalid(sub(field, key), "is required");
  const json& v = spec.at(key);
  if (!v.is_array() || v.empty()) throw_invalid(sub(field, key), "must be a non-empty array of numbers, got " + v.dump());
  VectorXd p(static_cast<Eigen::Index>(v.size()));
  for (std::size_t i = 0; i < v.size(); ++i) {
    const std::string f = sub(field, key) + "[" + std::to_string(i) + "]";
    if (!v[i].is_number()) throw_invalid(f, "must be a number, got " + v[i].dump());
    p(static_cast<Eigen::Index>(i)) = v[i].get<double>();
    if (!std::isfinite(p(static_cast<Eigen::Index>(i))))
      throw_invalid(f, "must be finite, got " + format_number(p(static_cast<Eigen::Index>(i))));
  }
  return p;
}

VectorXd strip_leading_zeros(const VectorXd& p) {
  Eigen::Index i = 0;
  while (i + 1 < p.size() && p(i) == 0.0) ++i;
  return p.tail(p.size() - i);
}

VectorXd conv(const VectorXd& a, const VectorXd& b) {
  VectorXd c = VectorXd::Zero(a.size() + b.size() - 1);
  for (Eigen::Index i = 0; i < a.size(); ++i)
    for (Eigen::Index j = 0; j < b.size(); ++j) c(i + j) += a(i) * b(j);
  return c;
}

VectorXd poly_power(const VectorXd& p, Eigen::Index k) {
  VectorXd r = VectorXd::Ones(1);
  for (Eigen::Index i = 0; i < k; ++i) r = conv(r, p);
  return r;
}

/// p(s) with s = c (z-1)/(z+1), multiplied by (z+1)^order: a polynomial of degree `order` in z.
VectorXd bilinear_poly(const VectorXd& p, double c, Eigen::Index order) {
  const Eigen::Index m = p.size() - 1;
  VectorXd zm1(2), zp1(2);
  zm1 << 1.0, -1.0;
  zp1 << 1.0, 1.0;
  VectorXd out = VectorXd::Zero(order + 1);
  for (Eigen::Index i = 0; i <= m; ++i) {
    const Eigen::Index power = m - i;  // coefficient p(i) multiplies s^power
    const VectorXd term = std::pow(c, static_cast<double>(power)) * conv(poly_power(zm1, power), poly_power(zp1, order - power));
    out += p(i) * term;
  }
  return out;
}

TransferFunction siso(VectorXd num, VectorXd den, double ts) {
  TransferFunction tf;
  tf.num = {{strip_leading_zeros(num)}};
  tf.den = {{strip_leading_zeros(den)}};
  tf.sample_time = ts;
  return tf;
}

/// Tustin map of a continuous SISO num/den, prewarped at `prewarp` rad/s (0: plain s = 2/Ts (z-1)/(z+1)).
/// Denominator normalised to a monic leading coefficient.
TransferFunction tustin(const VectorXd& num, const VectorXd& den, double ts, double prewarp, const std::string& field) {
  const double c = prewarp > 0.0 ? prewarp / std::tan(prewarp * ts / 2.0) : 2.0 / ts;
  const Eigen::Index order = std::max(num.size(), den.size()) - 1;
  VectorXd nz = bilinear_poly(num, c, order);
  VectorXd dz = strip_leading_zeros(bilinear_poly(den, c, order));
  if (dz.size() == 0 || dz(0) == 0.0)
    throw_invalid(field, "Tustin discretisation failed: the denominator has a root at s = 2/Ts");
  nz /= dz(0);
  dz /= dz(0);
  return siso(nz, dz, ts);
}

TransferFunction continuous_kind(const VectorXd& num, const VectorXd& den, double ts, double prewarp,
                                 const std::string& field) {
  if (ts > 0.0) return tustin(num, den, ts, prewarp, field);
  return siso(num, den, 0.0);
}

void require_below_nyquist(double w, double ts, const std::string& field) {
  if (ts > 0.0 && !(w < kPi / ts))
    throw_invalid(field, "must be below the Nyquist frequency π/sample_time = " + format_number(kPi / ts) +
                             " rad/s, got " + format_number(w));
}

double nonzero_gain(const json& spec, const std::string& field) {
  const double k = optional_number(spec, field, "gain", 1.0);
  if (k == 0.0) throw_invalid(sub(field, "gain"), "must be nonzero, got 0");
  return k;
}

TransferFunction build(const json& spec, const std::string& field, double inherited_ts) {
  if (!spec.is_object()) throw_invalid(field, "must be an object with a \"type\", got " + spec.dump());
  if (!spec.contains("type")) throw_invalid(sub(field, "type"), "is required");
  if (!spec.at("type").is_string()) throw_invalid(sub(field, "type"), "must be a string, got " + spec.at("type").dump());
  const std::string type = spec.at("type").get<std::string>();
  double ts = inherited_ts;
  if (spec.contains("sample_time")) {
    ts = number(spec, field, "sample_time");
    if (ts < 0.0) throw_invalid(sub(field, "sample_time"), "must be ≥ 0 (0 = continuous), got " + format_number(ts));
  }
  auto need_discrete = [&](const std::string& what) {
    if (!(ts > 0.0))
      throw_invalid(sub(field, "sample_time"), "a weight of type \"" + type + "\" (" + what +
                                                   ") is discrete and needs sample_time > 0, got " +
                                                   format_number(ts));
  };

  if (type == "constant") {
    check_keys(spec, field, {"type", "gain", "sample_time"}, type);
    return siso(VectorXd::Constant(1, number(spec, field, "gain")), VectorXd::Ones(1), ts);
  }
  if (type == "integrator") {
    check_keys(spec, field, {"type", "sample_time"}, type);
    need_discrete("z/(z-1)");
    return siso((VectorXd(2) << 1.0, 0.0).finished(), (VectorXd(2) << 1.0, -1.0).finished(), ts);
  }
  if (type == "double_integrator") {
    check_keys(spec, field, {"type", "sample_time"}, type);
    need_discrete("1/(z-1)^2");
    return siso(VectorXd::Ones(1), (VectorXd(3) << 1.0, -2.0, 1.0).finished(), ts);
  }
  if (type == "lowpass1") {
    check_keys(spec, field, {"type", "cutoff_rad_s", "gain", "inverse", "sample_time"}, type);
    const double wc = positive(spec, field, "cutoff_rad_s");
    const double k = nonzero_gain(spec, field);
    const bool inverse = optional_bool(spec, field, "inverse", false);
    require_below_nyquist(wc, ts, sub(field, "cutoff_rad_s"));
    VectorXd num = VectorXd::Constant(1, k * wc);
    VectorXd den = (VectorXd(2) << 1.0, wc).finished();
    if (inverse) std::swap(num, den);
    return continuous_kind(num, den, ts, wc, field);
  }
  if (type == "lowpass2") {
    check_keys(spec, field, {"type", "cutoff_rad_s", "damping", "gain", "inverse", "sample_time"}, type);
    const double wc = positive(spec, field, "cutoff_rad_s");
    const double zeta = positive(spec, field, "damping");
    const double k = nonzero_gain(spec, field);
    const bool inverse = optional_bool(spec, field, "inverse", false);
    require_below_nyquist(wc, ts, sub(field, "cutoff_rad_s"));
    VectorXd num = VectorXd::Constant(1, k * wc * wc);
    VectorXd den = (VectorXd(3) << 1.0, 2.0 * zeta * wc, wc * wc).finished();
    if (inverse) std::swap(num, den);
    return continuous_kind(num, den, ts, wc, field);
  }
  if (type == "notch") {
    check_keys(spec, field, {"type", "omega_min_rad_s", "omega_max_rad_s", "eps_bar", "eps_max", "sample_time"}, type);
    const double w1 = positive(spec, field, "omega_min_rad_s");
    const double w2 = positive(spec, field, "omega_max_rad_s");
    if (!(w2 > w1))
      throw_invalid(sub(field, "omega_max_rad_s"), "must exceed omega_min_rad_s = " + format_number(w1) + ", got " +
                                                       format_number(w2));
    const double eb = positive(spec, field, "eps_bar");
    if (!(eb < 1.0)) throw_invalid(sub(field, "eps_bar"), "must be in (0, 1), got " + format_number(eb));
    const double em = positive(spec, field, "eps_max");
    if (!(em < eb))
      throw_invalid(sub(field, "eps_max"), "must be below eps_bar = " + format_number(eb) + " (eq. 25), got " +
                                               format_number(em));
    require_below_nyquist(w2, ts, sub(field, "omega_max_rad_s"));
    const double alpha = (w2 - w1) / eb * std::sqrt((1.0 - eb * eb) / (1.0 - em * em));
    const double w0sq = w1 * w2;
    const VectorXd num = (VectorXd(3) << 1.0, alpha, w0sq).finished();
    const VectorXd den = (VectorXd(3) << 1.0, em * alpha, w0sq).finished();
    return continuous_kind(num, den, ts, std::sqrt(w0sq), field);
  }
  if (type == "product") {
    check_keys(spec, field, {"type", "factors", "sample_time"}, type);
    if (!spec.contains("factors")) throw_invalid(sub(field, "factors"), "is required");
    const json& factors = spec.at("factors");
    if (!factors.is_array() || factors.empty())
      throw_invalid(sub(field, "factors"), "must be a non-empty array of weights, got " + factors.dump());
    VectorXd num = VectorXd::Ones(1), den = VectorXd::Ones(1);
    double product_ts = -1.0;
    for (std::size_t i = 0; i < factors.size(); ++i) {
      const std::string f = sub(field, "factors") + "[" + std::to_string(i) + "]";
      const TransferFunction w = build(factors[i], f, ts);
      if (i == 0) {
        product_ts = w.sample_time;
      } else if (w.sample_time != product_ts) {
        throw_invalid(f + ".sample_time", "is " + format_number(w.sample_time) + " but factors[0] has " +
                                              format_number(product_ts) + " (all factors need the same sample time)");
      }
      num = conv(num, w.num[0][0]);
      den = conv(den, w.den[0][0]);
    }
    return siso(num, den, product_ts);
  }
  if (type == "tf") {
    check_keys(spec, field, {"type", "num", "den", "domain", "sample_time"}, type);
    const VectorXd num = strip_leading_zeros(coefficients(spec, field, "num"));
    const VectorXd den = strip_leading_zeros(coefficients(spec, field, "den"));
    if (den(0) == 0.0) throw_invalid(sub(field, "den"), "must not be identically zero");
    std::string domain = ts > 0.0 ? "z" : "s";
    if (spec.contains("domain")) {
      const json& d = spec.at("domain");
      if (!d.is_string() || (d.get<std::string>() != "s" && d.get<std::string>() != "z"))
        throw_invalid(sub(field, "domain"), "must be \"s\" or \"z\", got " + d.dump());
      domain = d.get<std::string>();
    }
    if (domain == "z") {
      need_discrete("coefficients in z");
      if (num.size() > den.size())
        throw_invalid(sub(field, "num"), "degree " + std::to_string(num.size() - 1) + " exceeds the degree " +
                                             std::to_string(den.size() - 1) + " of den (non-causal in z)");
      return siso(num, den, ts);
    }
    return continuous_kind(num, den, ts, 0.0, field);
  }
  throw_invalid(sub(field, "type"), "unknown weight type \"" + type +
                                        "\" (expected constant, integrator, double_integrator, lowpass1, "
                                        "lowpass2, notch, product or tf)");
}

cd horner(const VectorXd& p, cd x) {
  cd r(0.0, 0.0);
  for (Eigen::Index i = 0; i < p.size(); ++i) r = r * x + p(i);
  return r;
}

/// Coefficients of q(x) = p(x + 1) (Taylor shift, descending powers). Evaluating q at δ = z - 1 avoids the
/// cancellation of Horner in z close to z = 1, where the integrator weights have their poles.
VectorXd shift_by_one(VectorXd a) {
  const Eigen::Index n = a.size() - 1;
  for (Eigen::Index i = 0; i < n; ++i)
    for (Eigen::Index j = 1; j <= n - i; ++j) a(j) += a(j - 1);
  return a;
}

}  // namespace

TransferFunction make_weight(const nlohmann::json& spec, const std::string& field) { return build(spec, field, 0.0); }

VectorXcd evaluate_weight(const TransferFunction& weight, const VectorXd& frequencies) {
  if (weight.num.size() != 1 || weight.num[0].size() != 1 || weight.den.size() != 1 || weight.den[0].size() != 1)
    throw_invalid("weight", "must be SISO, got " + std::to_string(weight.outputs()) + "x" +
                                std::to_string(weight.inputs()));
  const VectorXd& num = weight.num[0][0];
  const VectorXd& den = weight.den[0][0];
  if (num.size() == 0 || den.size() == 0) throw_invalid("weight", "has an empty polynomial");
  validate_frequency_grid(frequencies, weight.sample_time, "frequencies");
  const bool discrete = weight.sample_time > 0.0;
  const VectorXd num1 = discrete ? shift_by_one(num) : num;
  const VectorXd den1 = discrete ? shift_by_one(den) : den;
  VectorXcd out(frequencies.size());
  for (Eigen::Index k = 0; k < frequencies.size(); ++k) {
    if (!discrete) {
      const cd s(0.0, frequencies(k));
      out(k) = horner(num, s) / horner(den, s);
      continue;
    }
    const double theta = frequencies(k) * weight.sample_time;
    if (theta < 1.0) {
      const double h = std::sin(0.5 * theta);
      const cd delta(-2.0 * h * h, std::sin(theta));  // exp(jθ) - 1 without cancellation
      out(k) = horner(num1, delta) / horner(den1, delta);
    } else {
      const cd z = std::polar(1.0, theta);
      out(k) = horner(num, z) / horner(den, z);
    }
  }
  return out;
}

}  // namespace fdtune
