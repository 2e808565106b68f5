// SDPA sparse format (.dat-s) reader and writer.
#include "fdtune/engine/sdp/sdpa_format.h"

#include "fdtune/engine/types.h"

#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>

namespace fdtune::sdp {
namespace {

/// Reads non-comment lines as whitespace-separated tokens with SDPA's extra separators.
class Tokens {
 public:
  Tokens(std::istream& in, std::string source) : in_(in), source_(std::move(source)) {}
  bool next(std::string& tok) {
    while (!(line_ >> tok)) {
      std::string raw;
      if (!std::getline(in_, raw)) return false;
      ++lineno_;
      if (!raw.empty() && (raw[0] == '"' || raw[0] == '*')) {
        const std::string key = "* objective offset:";
        if (raw.rfind(key, 0) == 0) offset_ = std::stod(raw.substr(key.size()));
        continue;
      }
      for (char& ch : raw)
        if (ch == ',' || ch == '(' || ch == ')' || ch == '{' || ch == '}' || ch == '\r') ch = ' ';
      line_.clear();
      line_.str(raw);
    }
    return true;
  }
  double number(const std::string& field) {
    std::string tok;
    if (!next(tok)) throw_invalid(where(field), "unexpected end of file");
    size_t used = 0;
    double v = 0;
    try {
      v = std::stod(tok, &used);
    } catch (const std::exception&) {
      used = 0;
    }
    if (used != tok.size()) throw_invalid(where(field), "expected a number, got '" + tok + "'");
    return v;
  }
  int integer(const std::string& field) {
    const double v = number(field);
    if (v != std::floor(v) || std::abs(v) > 2e9) throw_invalid(where(field), "expected an integer, got " + format_number(v));
    return static_cast<int>(v);
  }
  std::string where(const std::string& field) const {
    return source_ + ":" + std::to_string(lineno_) + ": " + field;
  }
  double offset() const { return offset_; }
  /// SDPA allows trailing text after m and nBlock ("2 =mdim").
  void skip_rest_of_line() {
    line_.clear();
    line_.str("");
  }

 private:
  std::istream& in_;
  std::string source_;
  std::istringstream line_;
  int lineno_ = 0;
  double offset_ = 0;
};

}  // namespace

SdpaProblem read_sdpa(std::istream& in, const std::string& source) {
  Tokens t(in, source);
  SdpaProblem p;
  p.num_variables = t.integer("m (number of variables)");
  t.skip_rest_of_line();
  if (p.num_variables < 0) throw_invalid(t.where("m"), "must be >= 0, got " + std::to_string(p.num_variables));
  const int nblocks = t.integer("nBlock");
  if (nblocks <= 0) throw_invalid(t.where("nBlock"), "must be positive, got " + std::to_string(nblocks));
  t.skip_rest_of_line();
  for (int b = 0; b < nblocks; ++b) {
    const int n = t.integer("blockStruct[" + std::to_string(b + 1) + "]");
    if (n == 0) throw_invalid(t.where("blockStruct[" + std::to_string(b + 1) + "]"), "block size 0");
    p.block_sizes.push_back(n);
  }
  p.c.resize(p.num_variables);
  for (int i = 0; i < p.num_variables; ++i) p.c(i) = t.number("c[" + std::to_string(i + 1) + "]");
  std::string tok;
  while (t.next(tok)) {
    Entry e{};
    size_t used = 0;
    double mv = 0;
    try {
      mv = std::stod(tok, &used);
    } catch (const std::exception&) {
      used = 0;
    }
    if (used != tok.size() || mv != std::floor(mv))
      throw_invalid(t.where("entry matrix number"), "expected an integer, got '" + tok + "'");
    e.matrix = static_cast<int>(mv);
    e.block = t.integer("entry block number") - 1;
    e.row = t.integer("entry row") - 1;
    e.col = t.integer("entry column") - 1;
    e.value = t.number("entry value");
    if (e.row > e.col) std::swap(e.row, e.col);
    if (e.matrix < 0 || e.matrix > p.num_variables)
      throw_invalid(t.where("entry matrix number"),
                    std::to_string(e.matrix) + " out of range 0.." + std::to_string(p.num_variables));
    if (e.block < 0 || e.block >= nblocks)
      throw_invalid(t.where("entry block number"), std::to_string(e.block + 1) + " out of range 1.." + std::to_string(nblocks));
    const int n = std::abs(p.block_sizes[e.block]);
    if (e.row < 0 || e.col >= n)
      throw_invalid(t.where("entry row/column"), "(" + std::to_string(e.row + 1) + ", " + std::to_string(e.col + 1) +
                                                     ") out of range 1.." + std::to_string(n));
    if (e.value != 0.0) p.entries.push_back(e);
  }
  p.objective_offset = t.offset();
  validate(p);
  return p;
}

SdpaProblem read_sdpa_file(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw_invalid("path", "cannot open '" + path + "'");
  return read_sdpa(in, path);
}

void write_sdpa(std::ostream& out, const SdpaProblem& p, const std::string& comment) {
  validate(p);
  char buf[64];
  std::istringstream lines(comment);
  std::string line;
  while (std::getline(lines, line)) out << "* " << line << "\n";
  if (p.objective_offset != 0.0) {
    std::snprintf(buf, sizeof buf, "%.17g", p.objective_offset);
    out << "* objective offset: " << buf << "\n";
  }
  out << p.num_variables << "\n" << p.block_sizes.size() << "\n";
  for (size_t b = 0; b < p.block_sizes.size(); ++b) out << (b ? " " : "") << p.block_sizes[b];
  out << "\n";
  for (int i = 0; i < p.num_variables; ++i) {
    std::snprintf(buf, sizeof buf, "%.17g", p.c(i));
    out << (i ? " " : "") << buf;
  }
  out << "\n";
  for (const Entry& e : p.entries) {
    std::snprintf(buf, sizeof buf, "%.17g", e.value);
    out << e.matrix << " " << e.block + 1 << " " << std::min(e.row, e.col) + 1 << " " << std::max(e.row, e.col) + 1
        << " " << buf << "\n";
  }
}

void write_sdpa_file(const std::string& path, const SdpaProblem& p, const std::string& comment) {
  std::ofstream out(path);
  if (!out) throw_invalid("path", "cannot write '" + path + "'");
  write_sdpa(out, p, comment);
  out.close();
  if (!out) throw_invalid("path", "write failed for '" + path + "'");
}

}  // namespace fdtune::sdp
