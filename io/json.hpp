#pragma once
// Minimal JSON object writer for summaries and reports (keys in insertion order).
// Non-finite numbers are written as null: no output file ever holds NaN.
#include <cmath>
#include <cstdint>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

namespace granaria::io {

inline std::string json_escape(const std::string& s) {
  std::string o = "\"";
  for (char c : s) {
    switch (c) {
      case '"': o += "\\\""; break;
      case '\\': o += "\\\\"; break;
      case '\n': o += "\\n"; break;
      case '\t': o += "\\t"; break;
      default:
        if (static_cast<unsigned char>(c) < 0x20) {
          char b[8];
          std::snprintf(b, sizeof b, "\\u%04x", c);
          o += b;
        } else {
          o += c;
        }
    }
  }
  return o + "\"";
}

inline std::string json_number(double v) {
  if (!std::isfinite(v)) return "null";
  std::ostringstream o;
  o.precision(17);
  o << v;
  return o.str();
}

inline std::string json_numbers(const std::vector<double>& v) {  // [a, b, ...]
  std::string o = "[";
  for (size_t i = 0; i < v.size(); ++i) o += (i ? ", " : "") + json_number(v[i]);
  return o + "]";
}

class JsonObject {
 public:
  JsonObject& num(const std::string& k, double v) { return raw(k, json_number(v)); }
  JsonObject& integer(const std::string& k, int64_t v) { return raw(k, std::to_string(v)); }
  JsonObject& str(const std::string& k, const std::string& v) { return raw(k, json_escape(v)); }
  JsonObject& boolean(const std::string& k, bool v) { return raw(k, v ? "true" : "false"); }
  JsonObject& raw(const std::string& k, const std::string& v) {
    items_.emplace_back(k, v);
    return *this;
  }
  std::string dump(int indent = 2) const {
    const std::string pad(size_t(indent), ' ');
    std::string o = "{\n";
    for (size_t i = 0; i < items_.size(); ++i)
      o += pad + json_escape(items_[i].first) + ": " + items_[i].second +
           (i + 1 < items_.size() ? ",\n" : "\n");
    return o + "}";
  }

 private:
  std::vector<std::pair<std::string, std::string>> items_;
};

}  // namespace granaria::io
