// Scratch folders for tests: named after the test process, removed at its end when every test
// passed (kept for inspection otherwise).
#pragma once
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <system_error>
#include <vector>

namespace granaria::testing_scratch {

inline std::vector<std::filesystem::path>& made_dirs() {
  static std::vector<std::filesystem::path> v;
  return v;
}

struct CleanupEnv : ::testing::Environment {
  void TearDown() override {
    if (!::testing::UnitTest::GetInstance()->Passed()) return;
    std::error_code ec;
    for (const auto& d : made_dirs()) std::filesystem::remove_all(d, ec);
  }
};

// Registered before main runs (one instance across translation units).
inline ::testing::Environment* const kCleanupEnv =
    ::testing::AddGlobalTestEnvironment(new CleanupEnv);

// <tmp>/<prefix>_<pid>[_<name>], emptied now and listed for removal at exit.
inline std::filesystem::path scratch_dir(const std::string& prefix, const std::string& name = "") {
  std::string leaf = prefix + "_" + std::to_string(::getpid());
  if (!name.empty()) leaf += "_" + name;
  const auto d = std::filesystem::temp_directory_path() / leaf;
  std::filesystem::remove_all(d);
  made_dirs().push_back(d);
  return d;
}

// Every file under dir but run.log (which a resume appends to), by path: its bytes.
inline std::map<std::string, std::string> files_but_log(const std::filesystem::path& dir) {
  std::map<std::string, std::string> m;
  for (const auto& e : std::filesystem::recursive_directory_iterator(dir))
    if (e.is_regular_file() && e.path().filename() != "run.log") {
      std::ifstream in(e.path(), std::ios::binary);
      std::stringstream ss;
      ss << in.rdbuf();
      m[e.path().string()] = ss.str();
    }
  return m;
}

}  // namespace granaria::testing_scratch
