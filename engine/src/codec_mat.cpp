// MATLAB .mat codec (libmatio) with MATLAB's frdata layout; see docs/FORMATS.md for the variables.
#include "atomic_file.h"
#include "fdtune/engine/codecs.h"

#include <matio.h>
#include <nlohmann/json.hpp>

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdint>
#include <limits>
#include <memory>
#include <mutex>
#include <stdexcept>
#include <system_error>

namespace fdtune {
namespace {

// matio reports details through its logger; keep the last message for our exceptions instead of
// letting it print to stderr.
thread_local std::string matio_message;
void matio_log(int, char* message) { matio_message = message ? message : ""; }
void init_matio_logging() {
  static std::once_flag once;
  std::call_once(once, [] { Mat_LogInitFunc("fdtune", matio_log); });
}
std::string matio_detail() {
  std::string m = matio_message;
  matio_message.clear();
  return m.empty() ? "" : " (matio: " + m + ")";
}

struct MatCloser {
  void operator()(mat_t* m) const { Mat_Close(m); }
};
struct VarFreer {
  void operator()(matvar_t* v) const { Mat_VarFree(v); }
};
using MatFile = std::unique_ptr<mat_t, MatCloser>;
using MatVar = std::unique_ptr<matvar_t, VarFreer>;

// --- strings: written as UTF-16 code units (what MATLAB writes for char), read from 8- or 16-bit.

std::vector<std::uint16_t> utf8_to_utf16(const std::string& s) {
  std::vector<std::uint16_t> out;
  for (std::size_t i = 0; i < s.size();) {
    const unsigned char c = static_cast<unsigned char>(s[i]);
    std::uint32_t cp = c;
    int extra = 0;
    if (c >= 0xF0) cp = c & 0x07u, extra = 3;
    else if (c >= 0xE0) cp = c & 0x0Fu, extra = 2;
    else if (c >= 0xC0) cp = c & 0x1Fu, extra = 1;
    ++i;
    for (int e = 0; e < extra && i < s.size(); ++e, ++i) cp = (cp << 6) | (static_cast<unsigned char>(s[i]) & 0x3Fu);
    if (cp >= 0x10000) {
      cp -= 0x10000;
      out.push_back(static_cast<std::uint16_t>(0xD800 + (cp >> 10)));
      out.push_back(static_cast<std::uint16_t>(0xDC00 + (cp & 0x3FF)));
    } else {
      out.push_back(static_cast<std::uint16_t>(cp));
    }
  }
  return out;
}

void append_utf8(std::string& out, std::uint32_t cp) {
  if (cp < 0x80) {
    out += static_cast<char>(cp);
  } else if (cp < 0x800) {
    out += static_cast<char>(0xC0 | (cp >> 6));
    out += static_cast<char>(0x80 | (cp & 0x3F));
  } else if (cp < 0x10000) {
    out += static_cast<char>(0xE0 | (cp >> 12));
    out += static_cast<char>(0x80 | ((cp >> 6) & 0x3F));
    out += static_cast<char>(0x80 | (cp & 0x3F));
  } else {
    out += static_cast<char>(0xF0 | (cp >> 18));
    out += static_cast<char>(0x80 | ((cp >> 12) & 0x3F));
    out += static_cast<char>(0x80 | ((cp >> 6) & 0x3F));
    out += static_cast<char>(0x80 | (cp & 0x3F));
  }
}

std::size_t numel(const matvar_t* v) {
  std::size_t n = 1;
  for (int r = 0; r < v->rank; ++r) n *= v->dims[r];
  return n;
}

std::string shape(const matvar_t* v) {
  std::string s;
  for (int r = 0; r < v->rank; ++r) s += (r ? "x" : "") + std::to_string(v->dims[r]);
  return s;
}

std::string read_string(const matvar_t* v, const std::string& field) {
  if (v == nullptr) throw_invalid(field, "missing");
  if (v->class_type != MAT_C_CHAR) throw_invalid(field, "expected a char array");
  if (v->rank > 2 || (v->rank == 2 && v->dims[0] > 1 && v->dims[1] > 1))
    throw_invalid(field, "expected a char row vector, got " + shape(v));
  const std::size_t n = numel(v);
  std::string out;
  if (n == 0) return out;
  if (v->data == nullptr) throw_invalid(field, "has no data");
  switch (v->data_type) {
    case MAT_T_UINT8:
    case MAT_T_INT8:
    case MAT_T_UTF8:
      out.assign(static_cast<const char*>(v->data), n);
      return out;
    case MAT_T_UINT16:
    case MAT_T_INT16:
    case MAT_T_UTF16: {
      const auto* u = static_cast<const std::uint16_t*>(v->data);
      for (std::size_t i = 0; i < n; ++i) {
        std::uint32_t cp = u[i];
        if (cp >= 0xD800 && cp < 0xDC00 && i + 1 < n) cp = 0x10000 + ((cp - 0xD800) << 10) + (u[++i] - 0xDC00);
        append_utf8(out, cp);
      }
      return out;
    }
    default:
      throw_invalid(field, "unsupported character encoding (matio data type " + std::to_string(v->data_type) + ")");
  }
}

MatVar make_string(const char* name, const std::string& s) {
  std::vector<std::uint16_t> units = utf8_to_utf16(s);
  size_t dims[2] = {1, units.size()};
  return MatVar(Mat_VarCreate(name, MAT_C_CHAR, MAT_T_UINT16, 2, dims, units.empty() ? nullptr : units.data(), 0));
}

MatVar make_string_cell(const char* name, const std::vector<std::string>& values) {
  size_t dims[2] = {values.size(), 1};
  MatVar cell(Mat_VarCreate(name, MAT_C_CELL, MAT_T_CELL, 2, dims, nullptr, 0));
  if (!cell) throw std::runtime_error(std::string("write_mat: cannot create cell ") + name + matio_detail());
  for (std::size_t i = 0; i < values.size(); ++i) {
    MatVar s = make_string(nullptr, values[i]);
    if (!s) throw std::runtime_error(std::string("write_mat: cannot create string in ") + name + matio_detail());
    Mat_VarSetCell(cell.get(), static_cast<int>(i), s.release());  // the cell owns it now
  }
  return cell;
}

std::vector<std::string> read_string_cell(const matvar_t* v, const std::string& field) {
  if (v == nullptr) throw_invalid(field, "missing");
  if (v->class_type != MAT_C_CELL) throw_invalid(field, "expected a cell array of char");
  const std::size_t n = numel(v);
  std::vector<std::string> out;
  for (std::size_t i = 0; i < n; ++i)
    out.push_back(read_string(Mat_VarGetCell(const_cast<matvar_t*>(v), static_cast<int>(i)),
                              field + "{" + std::to_string(i + 1) + "}"));
  return out;
}

/// Real or complex double array: pointers to the real and (possibly null) imaginary parts.
struct Doubles {
  const double* re = nullptr;
  const double* im = nullptr;
  std::size_t n = 0;
};

Doubles read_doubles(const matvar_t* v, const std::string& field, bool allow_complex) {
  if (v == nullptr) throw_invalid(field, "missing");
  if (v->class_type != MAT_C_DOUBLE || v->data_type != MAT_T_DOUBLE)
    throw_invalid(field, "expected a double array (matio class " + std::to_string(v->class_type) + ")");
  if (v->isComplex && !allow_complex) throw_invalid(field, "expected real values, got a complex array");
  Doubles d;
  d.n = numel(v);
  if (d.n == 0) return d;
  if (v->data == nullptr) throw_invalid(field, "has no data");
  if (v->isComplex) {
    const auto* split = static_cast<const mat_complex_split_t*>(v->data);
    d.re = static_cast<const double*>(split->Re);
    d.im = static_cast<const double*>(split->Im);
  } else {
    d.re = static_cast<const double*>(v->data);
  }
  return d;
}

double read_scalar(const matvar_t* v, const std::string& field) {
  const Doubles d = read_doubles(v, field, false);
  if (d.n != 1) throw_invalid(field, "expected a scalar, got " + shape(v));
  return d.re[0];
}

/// Checks that `v` is dims[0]×dims[1]×... allowing MATLAB's dropped trailing singleton dimensions.
void check_shape(const matvar_t* v, const std::vector<std::size_t>& dims, const std::string& field,
                 const std::string& meaning) {
  bool ok = v->rank >= 2;
  for (int r = 0; ok && r < v->rank; ++r) {
    const std::size_t expected = static_cast<std::size_t>(r) < dims.size() ? dims[static_cast<std::size_t>(r)] : 1;
    ok = v->dims[r] == expected;
  }
  for (std::size_t r = static_cast<std::size_t>(std::max(v->rank, 0)); ok && r < dims.size(); ++r) ok = dims[r] == 1;
  if (!ok) {
    std::string e;
    for (std::size_t r = 0; r < dims.size(); ++r) e += (r ? "x" : "") + std::to_string(dims[r]);
    throw_invalid(field, "expected " + e + " (" + meaning + "), got " + shape(v));
  }
}

MatVar read_var(mat_t* mat, const char* name) {
  matio_message.clear();
  return MatVar(Mat_VarRead(mat, name));
}

void write_var(mat_t* mat, MatVar var, const char* name, matio_compression compression, const std::string& path) {
  if (!var) throw std::runtime_error("write \"" + path + "\": cannot create variable " + name + matio_detail());
  if (Mat_VarWrite(mat, var.get(), compression) != 0)
    throw std::runtime_error("write \"" + path + "\": cannot write variable " + name + matio_detail());
}

}  // namespace

void write_mat(const FrequencyResponseSet& set, const std::string& path, MatVersion version) {
  init_matio_logging();
  set.validate();
  const std::size_t nf = set.frequencies.size(), np = set.operating_points.size();
  const std::size_t ny = set.outputs.size(), nu = set.inputs.size();

  std::vector<std::string> scheduling_names;
  for (const auto& [key, value] : set.operating_points.front().point.scheduling) scheduling_names.push_back(key);
  for (std::size_t p = 1; p < np; ++p) {
    std::vector<std::string> names;
    for (const auto& [key, value] : set.operating_points[p].point.scheduling) names.push_back(key);
    if (names != scheduling_names) {
      const auto join = [](const std::vector<std::string>& v) {
        std::string s;
        for (const auto& x : v) s += (s.empty() ? "" : ", ") + x;
        return s.empty() ? std::string("none") : s;
      };
      throw_invalid("operating_points[" + std::to_string(p) + "].scheduling",
                    "MAT files require every operating point to have the same scheduling names (operating_points[0] "
                    "has " + join(scheduling_names) + "; this one has " + join(names) + ")");
    }
  }

  const std::size_t block = ny * nu * nf;
  std::vector<double> re(block * np), im(block * np);
  bool any_variance = false;
  for (const auto& op : set.operating_points) any_variance = any_variance || !op.variance.empty();
  std::vector<double> var(any_variance ? block * np : 0, std::numeric_limits<double>::quiet_NaN());
  for (std::size_t p = 0; p < np; ++p) {
    const auto& op = set.operating_points[p];
    for (std::size_t k = 0; k < nf; ++k)
      for (std::size_t j = 0; j < nu; ++j)
        for (std::size_t i = 0; i < ny; ++i) {
          const std::size_t idx = i + ny * (j + nu * (k + nf * p));
          const auto r = static_cast<Eigen::Index>(i), c = static_cast<Eigen::Index>(j);
          re[idx] = op.response[k](r, c).real();
          im[idx] = op.response[k](r, c).imag();
          if (!op.variance.empty()) var[idx] = op.variance[k](r, c);
        }
  }
  std::vector<double> scheduling(np * scheduling_names.size());
  for (std::size_t p = 0; p < np; ++p)
    for (std::size_t s = 0; s < scheduling_names.size(); ++s)
      scheduling[p + np * s] = set.operating_points[p].point.scheduling.at(scheduling_names[s]);

  const mat_ft ft = version == MatVersion::V73 ? MAT_FT_MAT73 : MAT_FT_MAT5;
  const matio_compression compression =
      version == MatVersion::V5Uncompressed ? MAT_COMPRESSION_NONE : MAT_COMPRESSION_ZLIB;

  const std::string temp = detail::create_temp_file(path);
  try {
    matio_message.clear();
    MatFile mat(Mat_CreateVer(temp.c_str(), nullptr, ft));
    if (!mat) throw std::runtime_error("write \"" + path + "\": cannot create MAT file \"" + temp + "\"" + matio_detail());
    write_var(mat.get(), make_string("schema", FrequencyResponseSet::kSchema), "schema", compression, path);
    {
      size_t dims[4] = {ny, nu, nf, np};
      mat_complex_split_t split{re.data(), im.data()};
      write_var(mat.get(),
                MatVar(Mat_VarCreate("response", MAT_C_DOUBLE, MAT_T_DOUBLE, np > 1 ? 4 : 3, dims, &split, MAT_F_COMPLEX)),
                "response", compression, path);
      if (any_variance)
        write_var(mat.get(), MatVar(Mat_VarCreate("variance", MAT_C_DOUBLE, MAT_T_DOUBLE, np > 1 ? 4 : 3, dims, var.data(), 0)),
                  "variance", compression, path);
    }
    {
      size_t dims[2] = {nf, 1};
      std::vector<double> f = set.frequencies;
      write_var(mat.get(), MatVar(Mat_VarCreate("frequencies", MAT_C_DOUBLE, MAT_T_DOUBLE, 2, dims, f.data(), 0)),
                "frequencies", compression, path);
    }
    write_var(mat.get(), make_string("frequency_unit", to_string(set.frequency_unit)), "frequency_unit", compression, path);
    {
      size_t dims[2] = {1, 1};
      double ts = set.sample_time;
      write_var(mat.get(), MatVar(Mat_VarCreate("sample_time", MAT_C_DOUBLE, MAT_T_DOUBLE, 2, dims, &ts, 0)),
                "sample_time", compression, path);
    }
    write_var(mat.get(), make_string_cell("inputs", set.inputs), "inputs", compression, path);
    write_var(mat.get(), make_string_cell("outputs", set.outputs), "outputs", compression, path);
    std::vector<std::string> names;
    for (const auto& op : set.operating_points) names.push_back(op.point.name);
    write_var(mat.get(), make_string_cell("operating_points", names), "operating_points", compression, path);
    if (!scheduling_names.empty()) {
      write_var(mat.get(), make_string_cell("scheduling_names", scheduling_names), "scheduling_names", compression, path);
      size_t dims[2] = {np, scheduling_names.size()};
      write_var(mat.get(), MatVar(Mat_VarCreate("scheduling", MAT_C_DOUBLE, MAT_T_DOUBLE, 2, dims, scheduling.data(), 0)),
                "scheduling", compression, path);
    }
    if (Mat_Close(mat.release()) != 0)
      throw std::runtime_error("write \"" + path + "\": closing the MAT file failed" + matio_detail());
    // matio does not report failed fwrite calls (e.g. disk full), so read the file back before
    // it replaces `path`.
    std::string readback;
    try {
      readback = dump_json_checked(to_json(read_mat(temp)));
    } catch (const std::exception& e) {
      throw std::runtime_error("write \"" + path + "\": the written MAT file does not read back: " + e.what());
    }
    if (readback != dump_json_checked(to_json(set)))
      throw std::runtime_error("write \"" + path + "\": the written MAT file does not read back identically");
  } catch (...) {
    detail::discard_temp_file(temp);
    throw;
  }
  detail::commit_temp_file(temp, path);
}

FrequencyResponseSet read_mat(const std::string& path) {
  init_matio_logging();
  {
    // Report a missing or unreadable file with errno's text (matio only returns NULL).
    const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd < 0) throw std::system_error(errno, std::generic_category(), "cannot read \"" + path + "\"");
    ::close(fd);
  }
  matio_message.clear();
  MatFile mat(Mat_Open(path.c_str(), MAT_ACC_RDONLY));
  if (!mat) throw_invalid(path, "not a MAT file (v5 or v7.3)" + matio_detail());
  const auto field = [&](const std::string& name) { return path + ": " + name; };

  if (const MatVar schema = read_var(mat.get(), "schema")) {
    const std::string s = read_string(schema.get(), field("schema"));
    if (s != FrequencyResponseSet::kSchema)
      throw_invalid(field("schema"), "expected \"" + std::string(FrequencyResponseSet::kSchema) + "\", got \"" + s + "\"");
  }
  FrequencyResponseSet set;
  set.sample_time = read_scalar(read_var(mat.get(), "sample_time").get(), field("sample_time"));
  set.frequency_unit = parse_frequency_unit(read_string(read_var(mat.get(), "frequency_unit").get(), field("frequency_unit")),
                                            field("frequency_unit"));
  {
    const MatVar f = read_var(mat.get(), "frequencies");
    const Doubles d = read_doubles(f.get(), field("frequencies"), false);
    if (f->rank != 2 || (f->dims[0] != 1 && f->dims[1] != 1 && d.n != 0))
      throw_invalid(field("frequencies"), "expected a vector, got " + shape(f.get()));
    set.frequencies.assign(d.re, d.re + d.n);
  }
  set.inputs = read_string_cell(read_var(mat.get(), "inputs").get(), field("inputs"));
  set.outputs = read_string_cell(read_var(mat.get(), "outputs").get(), field("outputs"));
  const std::vector<std::string> names =
      read_string_cell(read_var(mat.get(), "operating_points").get(), field("operating_points"));
  const std::size_t nf = set.frequencies.size(), np = names.size(), ny = set.outputs.size(), nu = set.inputs.size();
  const std::vector<std::size_t> dims = {ny, nu, nf, np};
  const char* meaning = "outputs x inputs x frequencies x operating_points";

  const MatVar response = read_var(mat.get(), "response");
  const Doubles r = read_doubles(response.get(), field("response"), true);
  check_shape(response.get(), dims, field("response"), meaning);
  const MatVar variance = read_var(mat.get(), "variance");
  Doubles v;
  if (variance) {
    v = read_doubles(variance.get(), field("variance"), false);
    check_shape(variance.get(), dims, field("variance"), meaning);
  }

  std::vector<std::string> scheduling_names;
  Doubles s;
  {
    const MatVar sn = read_var(mat.get(), "scheduling_names");
    const MatVar sv = read_var(mat.get(), "scheduling");
    if (sn || sv) {
      scheduling_names = read_string_cell(sn.get(), field("scheduling_names"));
      s = read_doubles(sv.get(), field("scheduling"), false);
      check_shape(sv.get(), {np, scheduling_names.size()}, field("scheduling"), "operating_points x scheduling_names");
    }
    set.operating_points.resize(np);
    for (std::size_t p = 0; p < np; ++p) {
      auto& op = set.operating_points[p];
      op.point.name = names[p];
      for (std::size_t c = 0; c < scheduling_names.size(); ++c) op.point.scheduling[scheduling_names[c]] = s.re[p + np * c];
      op.response.assign(nf, MatrixXcd(static_cast<Eigen::Index>(ny), static_cast<Eigen::Index>(nu)));
      bool all_nan = variance != nullptr;
      for (std::size_t k = 0; k < nf; ++k)
        for (std::size_t j = 0; j < nu; ++j)
          for (std::size_t i = 0; i < ny; ++i) {
            const std::size_t idx = i + ny * (j + nu * (k + nf * p));
            op.response[k](static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(j)) =
                cd(r.re[idx], r.im ? r.im[idx] : 0.0);
            if (variance) all_nan = all_nan && std::isnan(v.re[idx]);
          }
      // A NaN-filled variance block marks a point without variance (see docs/FORMATS.md).
      if (variance && !all_nan) {
        op.variance.assign(nf, MatrixXd(static_cast<Eigen::Index>(ny), static_cast<Eigen::Index>(nu)));
        for (std::size_t k = 0; k < nf; ++k)
          for (std::size_t j = 0; j < nu; ++j)
            for (std::size_t i = 0; i < ny; ++i)
              op.variance[k](static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(j)) =
                  v.re[i + ny * (j + nu * (k + nf * p))];
      }
    }
  }
  try {
    set.validate();
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(path + ": " + e.what());
  }
  return set;
}

}  // namespace fdtune
