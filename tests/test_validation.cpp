// Every row of `granaria validate` as a GoogleTest check: one test per validation case, one
// expectation per row (engine/validation.cpp; oracles in contact-physics.md).
#include <gtest/gtest.h>

#include "engine/validation.hpp"

using namespace granaria;

class Validation : public ::testing::TestWithParam<std::string> {};

TEST_P(Validation, EveryRowPasses) {
  const auto rows = run_validation_case(GetParam());
  ASSERT_FALSE(rows.empty());
  for (const auto& r : rows) {
    if (r.gated) {
      EXPECT_TRUE(r.pass) << r.case_name << " / " << r.quantity << ": expected " << r.expected
                          << ", obtained " << r.obtained << ", rel_error " << r.rel_error
                          << " > tolerance " << r.tolerance;
    }
  }
}

INSTANTIATE_TEST_SUITE_P(Suite, Validation, ::testing::ValuesIn(validation_case_names()),
                         [](const auto& info) { return info.param; });
