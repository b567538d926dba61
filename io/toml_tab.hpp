#pragma once
// Reading one TOML table with key tracking: unknown keys are rejected by finish(), defaults are
// written back so the resolved config shows every value used, and every error names the file
// and the full key path. Used by io/config.cpp and by the config sections of other modules.
#include <cmath>
#include <optional>
#include <set>
#include <string>
#include <toml++/toml.h>
#include <vector>

#include "engine/errors.hpp"
#include "physics/vec.hpp"

namespace granaria::io {

// A table being read: records the keys asked for, so finish() can reject unknown ones, and
// writes defaults back so the resolved config shows every value used.
class Tab {
 public:
  Tab(toml::table& t, std::string path, const std::string& origin)
      : t_(t), path_(std::move(path)), origin_(origin) {}

  std::string key(const std::string& k) const { return path_.empty() ? k : path_ + "." + k; }
  [[noreturn]] void fail(const std::string& k, const std::string& what) const {
    throw InputError(origin_ + ": key '" + key(k) + "' " + what);
  }
  bool has(const std::string& k) {
    seen_.insert(k);
    return t_.contains(k);
  }

  double num(const std::string& k, std::optional<double> def = std::nullopt) {
    seen_.insert(k);
    auto* n = t_.get(k);
    if (!n) {
      if (!def) fail(k, "is required (a number) but missing");
      t_.insert_or_assign(k, *def);
      return *def;
    }
    if (auto v = n->value_exact<double>()) {
      // TOML's inf and nan: no key takes them (a density of inf passed as a time step of 0).
      if (!std::isfinite(*v)) fail(k, "must be a finite number, not " + std::string(std::isnan(*v) ? "nan" : "inf"));
      return *v;
    }
    if (auto v = n->value_exact<int64_t>()) return static_cast<double>(*v);
    fail(k, "must be a number, not " + type_name(*n));
  }
  int64_t integer(const std::string& k, std::optional<int64_t> def = std::nullopt) {
    seen_.insert(k);
    auto* n = t_.get(k);
    if (!n) {
      if (!def) fail(k, "is required (an integer) but missing");
      t_.insert_or_assign(k, *def);
      return *def;
    }
    if (auto v = n->value_exact<int64_t>()) return *v;
    fail(k, "must be an integer, not " + type_name(*n));
  }
  bool boolean(const std::string& k, bool def) {
    seen_.insert(k);
    auto* n = t_.get(k);
    if (!n) {
      t_.insert_or_assign(k, def);
      return def;
    }
    if (auto v = n->value_exact<bool>()) return *v;
    fail(k, "must be true or false, not " + type_name(*n));
  }
  std::string str(const std::string& k, std::optional<std::string> def = std::nullopt) {
    seen_.insert(k);
    auto* n = t_.get(k);
    if (!n) {
      if (!def) fail(k, "is required (a string) but missing");
      t_.insert_or_assign(k, *def);
      return *def;
    }
    if (auto v = n->value_exact<std::string>()) return *v;
    fail(k, "must be a string, not " + type_name(*n));
  }
  // A 2- or 3-vector of numbers; a 2-vector gets z = 0.
  Vec3 vec(const std::string& k, std::optional<Vec3> def = std::nullopt) {
    seen_.insert(k);
    auto* n = t_.get(k);
    if (!n) {
      if (!def) fail(k, "is required (an array of 2 or 3 numbers) but missing");
      t_.insert_or_assign(k, toml::array{(*def)[0], (*def)[1], (*def)[2]});
      return *def;
    }
    auto* a = n->as_array();
    if (!a || (a->size() != 2 && a->size() != 3))
      fail(k, "must be an array of 2 or 3 numbers");
    Vec3 v = Vec3::Zero();
    for (size_t i = 0; i < a->size(); ++i) {
      const auto& e = *a->get(i);
      if (auto d = e.value_exact<double>()) v[i] = *d;
      else if (auto q = e.value_exact<int64_t>()) v[i] = static_cast<double>(*q);
      else fail(k, "must be an array of numbers");
      if (!std::isfinite(v[i])) fail(k, "must be an array of finite numbers, not " + std::string(std::isnan(v[i]) ? "nan" : "inf"));
    }
    return v;
  }
  // Sub-table; created empty when absent (so its defaults appear in the resolved config).
  Tab sub(const std::string& k) {
    seen_.insert(k);
    auto* n = t_.get(k);
    if (!n) {
      t_.insert_or_assign(k, toml::table{});
      n = t_.get(k);
    }
    auto* t = n->as_table();
    if (!t) fail(k, "must be a table");
    return Tab(*t, key(k), origin_);
  }
  // Array of tables (may be absent: empty).
  std::vector<Tab> tables(const std::string& k) {
    seen_.insert(k);
    std::vector<Tab> out;
    auto* n = t_.get(k);
    if (!n) return out;
    auto* a = n->as_array();
    if (!a) fail(k, "must be an array of tables ([[" + key(k) + "]])");
    for (size_t i = 0; i < a->size(); ++i) {
      auto* t = a->get(i)->as_table();
      if (!t) fail(k, "must be an array of tables ([[" + key(k) + "]])");
      out.emplace_back(*t, key(k) + "[" + std::to_string(i) + "]", origin_);
    }
    return out;
  }
  void finish() const {
    for (auto&& [k, v] : t_) {
      const std::string ks(k.str());
      if (!seen_.count(ks)) {
        std::string known;
        for (const auto& s : seen_) known += (known.empty() ? "" : ", ") + s;
        throw InputError(origin_ + ": unknown key '" + key(ks) + "'" +
                         (known.empty() ? "" : " (known here: " + known + ")"));
      }
    }
  }
  const std::string& path() const { return path_; }
  const std::string& origin() const { return origin_; }
  toml::table& table() { return t_; }

 private:
  static std::string type_name(const toml::node& n) {
    switch (n.type()) {
      case toml::node_type::string: return "a string";
      case toml::node_type::integer: return "an integer";
      case toml::node_type::floating_point: return "a float";
      case toml::node_type::boolean: return "a boolean";
      case toml::node_type::array: return "an array";
      case toml::node_type::table: return "a table";
      default: return "a date/time";
    }
  }
  toml::table& t_;
  std::string path_;
  std::string origin_;
  std::set<std::string> seen_;
};


}  // namespace granaria::io
