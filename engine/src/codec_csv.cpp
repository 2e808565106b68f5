// CSV codec for FRF sets (layout in docs/FORMATS.md): '#' metadata lines, a header row, one row per
// operating point and frequency. Numbers are written as %.17g so that the round trip is exact.
#include "fdtune/engine/codecs.h"

#include <charconv>
#include <cmath>
#include <map>
#include <optional>

namespace fdtune {
namespace {

std::string format_double(double v) {
  char buffer[40];
  const auto result = std::to_chars(buffer, buffer + sizeof buffer, v, std::chars_format::general, 17);
  return std::string(buffer, result.ptr);
}

std::string quote(const std::string& field, const std::string& what) {
  if (field.find_first_of("\r\n") != std::string::npos)
    throw_invalid(what, "CSV cannot hold a line break in \"" + field + "\"");
  const bool needs = field.empty() || field.find_first_of(",\"") != std::string::npos || field.front() == ' ' ||
                     field.back() == ' ' || field.front() == '#';
  if (!needs) return field;
  std::string out = "\"";
  for (const char c : field) {
    if (c == '"') out += '"';
    out += c;
  }
  return out + "\"";
}

std::string unit_column(FrequencyUnit unit) {
  return unit == FrequencyUnit::Hertz ? "frequency_Hz" : "frequency_rad_s";
}

std::string channel(const std::string& output, const std::string& input) { return output + "/" + input; }

struct Columns {
  std::vector<std::string> names;
  std::size_t response_begin = 2;  ///< re/im pairs, row-major over (output, input)
  std::size_t variance_begin = 0;  ///< var columns (0 = none)
};

Columns columns(const FrequencyResponseSet& set, FrequencyUnit unit, bool variance) {
  Columns c;
  c.names = {"operating_point", unit_column(unit)};
  for (const auto& y : set.outputs)
    for (const auto& u : set.inputs) {
      c.names.push_back("re(" + channel(y, u) + ")");
      c.names.push_back("im(" + channel(y, u) + ")");
    }
  if (variance) {
    c.variance_begin = c.names.size();
    for (const auto& y : set.outputs)
      for (const auto& u : set.inputs) c.names.push_back("var(" + channel(y, u) + ")");
  }
  return c;
}

/// One CSV record: fields with their 1-based column numbers.
std::vector<std::string> split_record(const std::string& line, std::size_t line_no) {
  std::vector<std::string> fields;
  std::string field;
  std::size_t i = 0;
  for (;;) {
    field.clear();
    if (i < line.size() && line[i] == '"') {
      ++i;
      for (;;) {
        if (i >= line.size())
          throw_invalid("line " + std::to_string(line_no) + ", column " + std::to_string(fields.size() + 1),
                        "unterminated quoted field");
        if (line[i] == '"') {
          if (i + 1 < line.size() && line[i + 1] == '"') {
            field += '"';
            i += 2;
            continue;
          }
          ++i;
          break;
        }
        field += line[i++];
      }
      if (i < line.size() && line[i] != ',')
        throw_invalid("line " + std::to_string(line_no) + ", column " + std::to_string(fields.size() + 1),
                      "unexpected text after a quoted field");
    } else {
      while (i < line.size() && line[i] != ',') field += line[i++];
    }
    fields.push_back(field);
    if (i >= line.size()) break;
    ++i;  // the comma
  }
  return fields;
}

std::string location(std::size_t line, std::size_t column) {
  return "line " + std::to_string(line) + ", column " + std::to_string(column);
}

std::optional<double> parse_double(std::string text) {
  const auto first = text.find_first_not_of(" \t");
  if (first == std::string::npos) return std::nullopt;
  const auto last = text.find_last_not_of(" \t");
  text = text.substr(first, last - first + 1);
  if (text.front() == '+') text.erase(0, 1);
  double v = 0.0;
  const auto result = std::from_chars(text.data(), text.data() + text.size(), v);
  if (result.ec != std::errc() || result.ptr != text.data() + text.size()) return std::nullopt;
  return v;
}

double finite_number(const std::string& text, std::size_t line, std::size_t column, const std::string& what) {
  const std::optional<double> v = parse_double(text);
  if (!v || !std::isfinite(*v))
    throw_invalid(location(line, column) + " (" + what + ")", "expected a finite number, got \"" + text + "\"");
  return *v;
}

struct Meta {
  std::vector<std::string> fields;
  std::size_t line = 0;
};

}  // namespace

std::string to_csv(const FrequencyResponseSet& set) {
  set.validate();
  bool any_variance = false;
  for (const auto& op : set.operating_points) any_variance = any_variance || !op.variance.empty();
  const Columns cols = columns(set, set.frequency_unit, any_variance);

  std::string out = "# schema," + std::string(FrequencyResponseSet::kSchema) + "\n";
  out += "# sample_time," + format_double(set.sample_time) + "\n";
  out += "# frequency_unit," + to_string(set.frequency_unit) + "\n";
  out += "# inputs";
  for (std::size_t i = 0; i < set.inputs.size(); ++i)
    out += "," + quote(set.inputs[i], "inputs[" + std::to_string(i) + "]");
  out += "\n# outputs";
  for (std::size_t i = 0; i < set.outputs.size(); ++i)
    out += "," + quote(set.outputs[i], "outputs[" + std::to_string(i) + "]");
  out += "\n";
  for (std::size_t p = 0; p < set.operating_points.size(); ++p) {
    const auto& point = set.operating_points[p].point;
    const std::string field = "operating_points[" + std::to_string(p) + "]";
    out += "# operating_point," + quote(point.name, field + ".name");
    for (const auto& [key, value] : point.scheduling)
      out += "," + quote(key + "=" + format_double(value), field + ".scheduling");
    out += "\n";
  }
  for (std::size_t c = 0; c < cols.names.size(); ++c)
    out += (c ? "," : "") + quote(cols.names[c], "header");
  out += "\n";

  for (std::size_t p = 0; p < set.operating_points.size(); ++p) {
    const auto& op = set.operating_points[p];
    const std::string name = quote(op.point.name, "operating_points[" + std::to_string(p) + "].name");
    for (std::size_t k = 0; k < set.frequencies.size(); ++k) {
      out.append(name).append(",").append(format_double(set.frequencies[k]));
      for (Eigen::Index i = 0; i < set.ny(); ++i)
        for (Eigen::Index j = 0; j < set.nu(); ++j)
          out.append(",").append(format_double(op.response[k](i, j).real())).append(",").append(
              format_double(op.response[k](i, j).imag()));
      if (any_variance)
        for (Eigen::Index i = 0; i < set.ny(); ++i)
          for (Eigen::Index j = 0; j < set.nu(); ++j) {
            out += ',';
            if (!op.variance.empty()) out += format_double(op.variance[k](i, j));
          }
      out += "\n";
    }
  }
  return out;
}

namespace {

/// The lines of a CSV text sorted by kind: metadata, operating points, the header row, data rows.
struct CsvSections {
  std::map<std::string, Meta> meta;
  std::vector<Meta> point_lines;
  std::vector<std::pair<std::string, std::size_t>> rows;  // data lines after the header, with their numbers
  std::optional<Meta> header;
};

CsvSections scan_csv(const std::string& text) {
  CsvSections s;
  std::size_t line_no = 0, begin = 0;
  while (begin <= text.size()) {
    std::size_t end = text.find('\n', begin);
    if (end == std::string::npos) end = text.size();
    std::string line = text.substr(begin, end - begin);
    begin = end + 1;
    ++line_no;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.find_first_not_of(" \t") == std::string::npos) {
      if (end == text.size()) break;
      continue;
    }
    if (line.front() == '#') {
      std::string body = line.substr(1);
      if (!body.empty() && body.front() == ' ') body.erase(0, 1);
      Meta m{split_record(body, line_no), line_no};
      const std::string key = m.fields.front();
      if (key == "operating_point") {
        s.point_lines.push_back(std::move(m));
      } else if (key == "schema" || key == "sample_time" || key == "frequency_unit" || key == "inputs" ||
                 key == "outputs") {
        if (s.meta.count(key))
          throw_invalid("line " + std::to_string(line_no), "duplicate '# " + key + "' line (first on line " +
                                                               std::to_string(s.meta[key].line) + ")");
        s.meta[key] = std::move(m);
      }  // other comment lines are free text
    } else if (!s.header) {
      s.header = Meta{split_record(line, line_no), line_no};
    } else {
      s.rows.emplace_back(std::move(line), line_no);
    }
    if (end == text.size()) break;
  }

  return s;
}

/// Schema, sample time, frequency unit and channel names from the '# key,...' lines.
void read_csv_meta(const std::map<std::string, Meta>& meta, FrequencyResponseSet& set) {
  const auto required = [&](const std::string& key) -> const Meta& {
    const auto it = meta.find(key);
    if (it == meta.end()) throw_invalid(key, "missing '# " + key + ",...' line in the CSV header");
    return it->second;
  };
  const auto single = [&](const std::string& key) -> std::pair<std::string, std::size_t> {
    const Meta& m = required(key);
    if (m.fields.size() != 2)
      throw_invalid("line " + std::to_string(m.line), "'# " + key + "' expects exactly one value, got " +
                                                          std::to_string(m.fields.size() - 1));
    return {m.fields[1], m.line};
  };

  const auto [schema, schema_line] = single("schema");
  if (schema != FrequencyResponseSet::kSchema)
    throw_invalid(location(schema_line, 2) + " (schema)",
                  "expected \"" + std::string(FrequencyResponseSet::kSchema) + "\", got \"" + schema + "\"");
  const auto [ts_text, ts_line] = single("sample_time");
  set.sample_time = finite_number(ts_text, ts_line, 2, "sample_time");
  const auto [unit_text, unit_line] = single("frequency_unit");
  set.frequency_unit = parse_frequency_unit(unit_text, location(unit_line, 2) + " (frequency_unit)");
  set.inputs.assign(required("inputs").fields.begin() + 1, required("inputs").fields.end());
  set.outputs.assign(required("outputs").fields.begin() + 1, required("outputs").fields.end());
  if (set.inputs.empty()) throw_invalid("line " + std::to_string(required("inputs").line), "no input names");
  if (set.outputs.empty()) throw_invalid("line " + std::to_string(required("outputs").line), "no output names");

}

/// The '# operating_point,name,key=value,...' lines; returns each name's index.
std::map<std::string, std::size_t> read_csv_points(const std::vector<Meta>& point_lines, FrequencyResponseSet& set) {
  std::map<std::string, std::size_t> point_index;
  for (const Meta& m : point_lines) {
    if (m.fields.size() < 2) throw_invalid(location(m.line, 2), "operating point name missing");
    OperatingPointResponse op;
    op.point.name = m.fields[1];
    if (!point_index.emplace(op.point.name, set.operating_points.size()).second)
      throw_invalid(location(m.line, 2), "duplicate operating point \"" + op.point.name + "\"");
    for (std::size_t c = 2; c < m.fields.size(); ++c) {
      const std::string& f = m.fields[c];
      const auto eq = f.find_last_of('=');
      if (eq == std::string::npos || eq == 0)
        throw_invalid(location(m.line, c + 1), "expected name=value, got \"" + f + "\"");
      const std::string key = f.substr(0, eq);
      if (op.point.scheduling.count(key))
        throw_invalid(location(m.line, c + 1), "duplicate scheduling value \"" + key + "\"");
      op.point.scheduling[key] = finite_number(f.substr(eq + 1), m.line, c + 1, "scheduling " + key);
    }
    set.operating_points.push_back(std::move(op));
  }

  return point_index;
}

/// The header row checked against the columns the channels imply (with or without variance).
Columns read_csv_header(const std::optional<Meta>& header, const FrequencyResponseSet& set) {
  if (!header) throw_invalid("CSV", "no header row (operating_point," + unit_column(set.frequency_unit) + ",...)");
  const Columns plain = columns(set, set.frequency_unit, false);
  const Columns with_var = columns(set, set.frequency_unit, true);
  const Columns cols = header->fields.size() == with_var.names.size() ? with_var : plain;
  if (header->fields.size() != cols.names.size())
    throw_invalid("line " + std::to_string(header->line),
                  "header has " + std::to_string(header->fields.size()) + " columns, expected " +
                      std::to_string(plain.names.size()) + " (or " + std::to_string(with_var.names.size()) +
                      " with variance) for " + std::to_string(set.outputs.size()) + " outputs and " +
                      std::to_string(set.inputs.size()) + " inputs");
  for (std::size_t c = 0; c < cols.names.size(); ++c)
    if (header->fields[c] != cols.names[c])
      throw_invalid(location(header->line, c + 1),
                    "expected header \"" + cols.names[c] + "\", got \"" + header->fields[c] + "\"");

  return cols;
}

/// The data rows: each point's grid (with line numbers), responses and variances.
void read_csv_rows(const std::vector<std::pair<std::string, std::size_t>>& rows, const Columns& cols,
                   const std::map<std::string, std::size_t>& point_index, FrequencyResponseSet& set,
                   std::vector<std::vector<double>>& grids, std::vector<std::vector<std::size_t>>& grid_lines) {
  const Eigen::Index ny = set.ny(), nu = set.nu();
  grids.assign(set.operating_points.size(), {});
  grid_lines.assign(set.operating_points.size(), {});
  std::vector<int> variance_state(set.operating_points.size(), -1);  // -1 unknown, 0 absent, 1 present
  for (const auto& [line, number] : rows) {
    const std::vector<std::string> f = split_record(line, number);
    if (f.size() != cols.names.size())
      throw_invalid("line " + std::to_string(number),
                    "expected " + std::to_string(cols.names.size()) + " columns, got " + std::to_string(f.size()));
    const auto it = point_index.find(f[0]);
    if (it == point_index.end())
      throw_invalid(location(number, 1), "operating point \"" + f[0] + "\" is not declared in a '# operating_point' line");
    const std::size_t p = it->second;
    auto& op = set.operating_points[p];
    grids[p].push_back(finite_number(f[1], number, 2, cols.names[1]));
    grid_lines[p].push_back(number);
    MatrixXcd m(ny, nu);
    std::size_t c = cols.response_begin;
    for (Eigen::Index i = 0; i < ny; ++i)
      for (Eigen::Index j = 0; j < nu; ++j, c += 2)
        m(i, j) = cd(finite_number(f[c], number, c + 1, cols.names[c]),
                     finite_number(f[c + 1], number, c + 2, cols.names[c + 1]));
    op.response.push_back(std::move(m));
    if (cols.variance_begin != 0) {
      bool empty = true, full = true;
      for (std::size_t v = cols.variance_begin; v < f.size(); ++v) {
        const bool blank = f[v].find_first_not_of(" \t") == std::string::npos;
        empty = empty && blank;
        full = full && !blank;
      }
      if (!empty && !full)
        throw_invalid("line " + std::to_string(number), "variance columns must be all filled or all empty");
      const int state = full ? 1 : 0;
      if (variance_state[p] != -1 && variance_state[p] != state)
        throw_invalid("line " + std::to_string(number), "operating point \"" + f[0] +
                                                            "\" has variance on some rows but not on others");
      variance_state[p] = state;
      if (full) {
        MatrixXd var(ny, nu);
        std::size_t vc = cols.variance_begin;
        for (Eigen::Index i = 0; i < ny; ++i)
          for (Eigen::Index j = 0; j < nu; ++j, ++vc) var(i, j) = finite_number(f[vc], number, vc + 1, cols.names[vc]);
        op.variance.push_back(std::move(var));
      }
    }
  }

}

/// Every operating point has the first one's frequency grid, which becomes the set's.
void read_csv_grid(const std::vector<std::vector<double>>& grids, const std::vector<std::vector<std::size_t>>& grid_lines,
                   FrequencyResponseSet& set) {
  if (!set.operating_points.empty()) {
    set.frequencies = grids[0];
    for (std::size_t p = 1; p < grids.size(); ++p) {
      const std::string& name = set.operating_points[p].point.name;
      if (grids[p].size() != grids[0].size())
        throw_invalid("operating point \"" + name + "\"",
                      "has " + std::to_string(grids[p].size()) + " rows, expected " + std::to_string(grids[0].size()) +
                          " (as \"" + set.operating_points[0].point.name + "\")");
      for (std::size_t k = 0; k < grids[p].size(); ++k)
        if (grids[p][k] != grids[0][k])
          throw_invalid(location(grid_lines[p][k], 2),
                        "frequency " + format_number(grids[p][k]) + " differs from row " + std::to_string(k + 1) +
                            " of \"" + set.operating_points[0].point.name + "\" (" + format_number(grids[0][k]) +
                            "); all operating points share one grid");
    }
  }
}

}  // namespace

FrequencyResponseSet frf_set_from_csv(const std::string& text) {
  const CsvSections sections = scan_csv(text);
  FrequencyResponseSet set;
  read_csv_meta(sections.meta, set);
  const std::map<std::string, std::size_t> point_index = read_csv_points(sections.point_lines, set);
  const Columns cols = read_csv_header(sections.header, set);
  std::vector<std::vector<double>> grids;
  std::vector<std::vector<std::size_t>> grid_lines;
  read_csv_rows(sections.rows, cols, point_index, set, grids, grid_lines);
  read_csv_grid(grids, grid_lines, set);
  set.validate();
  return set;
}

}  // namespace fdtune
