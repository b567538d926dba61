include(GoogleTest)
file(GLOB TEST_SRC CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_executable(granaria_tests ${TEST_SRC})
target_link_libraries(granaria_tests PRIVATE granaria_io GTest::gtest GTest::gtest_main)
target_compile_definitions(granaria_tests PRIVATE
  GRANARIA_SOURCE_DIR="${CMAKE_SOURCE_DIR}"
  GRANARIA_BINARY="$<TARGET_FILE:granaria>")
add_dependencies(granaria_tests granaria)
# TIMEOUT: a lost wake-up hangs a test (Team.*); fail it instead of the CI run.
gtest_discover_tests(granaria_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300 ENVIRONMENT "OMP_NUM_THREADS=2;OMP_WAIT_POLICY=active;GOMP_SPINCOUNT=3000000")

# Google Benchmark microbenchmarks of the kernels (not run by ctest): build/granaria_microbench
find_package(benchmark REQUIRED)
add_executable(granaria_microbench ${CMAKE_CURRENT_SOURCE_DIR}/microbench/kernels.cpp)
target_link_libraries(granaria_microbench PRIVATE granaria_io benchmark::benchmark)
target_compile_definitions(granaria_microbench PRIVATE GRANARIA_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
set_target_properties(granaria_microbench PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
