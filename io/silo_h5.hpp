#pragma once
// Small HDF5 C-API helpers shared by the packing file and the snapshots (io/silo_packing.cpp).
#include <hdf5.h>

#include <cstdint>
#include <string>
#include <vector>

namespace granaria::io::h5 {
void check(herr_t e, const std::string& what);
// Files, groups and datasets without HDF5's object timestamps (on by default): the same state
// then writes the same bytes, so a rewritten packing or snapshot compares equal to the first.
hid_t create_file(const std::string& path);
hid_t create_group(hid_t loc, const std::string& name);
void attr_str(hid_t loc, const std::string& name, const std::string& v);
void attr_num(hid_t loc, const std::string& name, double v);
std::string read_attr_str(hid_t loc, const std::string& name);
double read_attr_num(hid_t loc, const std::string& name);
// Dataset of rows x cols (cols == 1: one-dimensional). T: double, uint32_t, int32_t.
template <class T> void write(hid_t loc, const std::string& name, const T* data, size_t rows, size_t cols);
template <class T> std::vector<T> read(hid_t loc, const std::string& name);
}  // namespace granaria::io::h5
