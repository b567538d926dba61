cmake_minimum_required(VERSION 3.25)
project(granaria VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
# Release = -O3, no fast-math (no value-unsafe FP reordering): results must stay bit-reproducible.
set(CMAKE_CXX_FLAGS_RELEASE "-O3 -DNDEBUG")
# No FMA contraction either (GCC contracts a * b + c by default in C++ when the target has
# FMA, e.g. -march=native): the two-lane and scalar integrations (engine/integrate.hpp) and
# every build must round each product. The baseline x86-64 target has no FMA: same bits.
add_compile_options($<$<COMPILE_LANG_AND_ID:CXX,GNU,Clang>:-ffp-contract=off>)

option(GRANARIA_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(GRANARIA_TESTS "Build the GoogleTest suite" ON)
option(GRANARIA_BENCH "Build the Google Benchmark microbenchmarks" ON)
if(GRANARIA_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(OpenMP REQUIRED)
find_package(HDF5 REQUIRED COMPONENTS C)
find_package(spdlog REQUIRED)
find_package(fmt REQUIRED)
find_package(tomlplusplus REQUIRED)
find_package(CLI11 REQUIRED)
# libcrypto (already a dependency of Debian's HDF5): hardware SHA-256 for checkpoint checksums,
# ~20x the portable engine/sha256.cpp (io/checkpoint.cpp).
find_package(OpenSSL REQUIRED COMPONENTS Crypto)

add_compile_options(-Wall -Wextra -Wno-unknown-pragmas)
# Eigen must not reorder floating-point sums differently per build: no vectorised reductions
# depend on alignment here, but keep it explicit.
add_compile_definitions(EIGEN_DONT_PARALLELIZE)

# physics/: header-only laws.
add_library(granaria_physics INTERFACE)
target_include_directories(granaria_physics INTERFACE ${CMAKE_SOURCE_DIR})
target_link_libraries(granaria_physics INTERFACE Eigen3::Eigen)

# engine/: store, grid, contacts, walls, integrator, run loop.
file(GLOB ENGINE_SRC CONFIGURE_DEPENDS engine/*.cpp)
add_library(granaria_engine STATIC ${ENGINE_SRC})
target_link_libraries(granaria_engine PUBLIC granaria_physics OpenMP::OpenMP_CXX)

# io/: config, checkpoints, output, CLI.
file(GLOB IO_SRC CONFIGURE_DEPENDS io/*.cpp)
list(REMOVE_ITEM IO_SRC ${CMAKE_SOURCE_DIR}/io/main.cpp)
add_library(granaria_io STATIC ${IO_SRC})
target_compile_definitions(granaria_io PUBLIC GRANARIA_VERSION="${PROJECT_VERSION}"
                           PRIVATE GRANARIA_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
target_include_directories(granaria_io PUBLIC ${HDF5_INCLUDE_DIRS})
target_link_libraries(granaria_io PUBLIC granaria_engine ${HDF5_C_LIBRARIES} spdlog::spdlog
                      fmt::fmt tomlplusplus::tomlplusplus CLI11::CLI11 OpenSSL::Crypto)

add_executable(granaria io/main.cpp)
target_link_libraries(granaria PRIVATE granaria_io)

if(GRANARIA_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  add_subdirectory(tests)
endif()
