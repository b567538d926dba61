#pragma once
// Small HDF5 C-API helpers shared by the packing file, the snapshots and the checkpoints
// (io/silo_packing.cpp).
#include <hdf5.h>

#include <cstdint>
#include <string>
#include <vector>

namespace granaria::io::h5 {
void check(herr_t e, const std::string& what);
// Files, groups and datasets without HDF5's object timestamps (on by default): the same state
// then writes the same bytes, so a rewritten packing or snapshot compares equal to the first.
// Every file is built in memory (the core driver, no backing store) and then written by
// write_image. Writing a file itself, HDF5 failed a full disk at its flush, kept the file open,
// and crashed at exit closing it again (SIGSEGV in H5F__close_cb): the image's I/O is ours.
hid_t create_file();                        // in memory, untimed
hid_t create_memory_file(hid_t fcpl);       // in memory, with this creation list (H5P_DEFAULT)
// The file's bytes, without the user block (H5Pset_userblock: the file's first bytes, whatever
// the writer puts there); closes the file.
std::vector<unsigned char> take_image(hid_t file);
// Creates or truncates path, writes prefix (the user block, if any) and the image, and fsyncs
// them; on failure removes path and throws std::runtime_error naming it and the system's reason.
void write_image(const std::string& path, const std::string& prefix, const std::vector<unsigned char>& image);
hid_t create_group(hid_t loc, const std::string& name);
void attr_str(hid_t loc, const std::string& name, const std::string& v);
void attr_num(hid_t loc, const std::string& name, double v);
std::string read_attr_str(hid_t loc, const std::string& name);
double read_attr_num(hid_t loc, const std::string& name);
// Dataset of rows x cols (cols == 1: one-dimensional). T: double, uint32_t, int32_t.
template <class T> void write(hid_t loc, const std::string& name, const T* data, size_t rows, size_t cols);
template <class T> std::vector<T> read(hid_t loc, const std::string& name);
}  // namespace granaria::io::h5
