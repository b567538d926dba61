// The keys of a summary.json (top level, and within "phases") that docs/cli.md and
// docs/config.md do not name as `key`: every key a run writes is documented.
#pragma once
#include <fstream>
#include <regex>
#include <sstream>
#include <string>

namespace granaria::testing_docs {

// Joined by ", "; empty when every key is documented.
inline std::string undocumented_summary_keys(const std::string& summary_json) {
  std::string docs;
  for (const char* f : {"/docs/cli.md", "/docs/config.md"}) {
    std::ifstream in(std::string(GRANARIA_SOURCE_DIR) + f);
    std::stringstream s;
    s << in.rdbuf();
    docs += s.str();
  }
  std::string missing;
  // summary.json is written with one key a line: two spaces at the top level, four in "phases".
  const std::regex key(R"(^(  |    )\"([A-Za-z0-9_]+)\":)");
  std::istringstream lines(summary_json);
  for (std::string l; std::getline(lines, l);) {
    std::smatch m;
    if (!std::regex_search(l, m, key)) continue;
    std::string quoted(1, '`');
    quoted += m[2].str();
    quoted += '`';
    if (docs.find(quoted) == std::string::npos) missing.append(missing.empty() ? "" : ", ").append(m[2].str());
  }
  return missing;
}

}  // namespace granaria::testing_docs
