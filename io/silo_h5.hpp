#pragma once
// Small HDF5 C-API helpers shared by the packing file, the snapshots and the checkpoints
// (io/silo_packing.cpp).
#include <hdf5.h>

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace granaria::io::h5 {
void check(herr_t e, const std::string& what);
// Files, groups and datasets without HDF5's object timestamps (on by default): the same state
// then writes the same bytes, so a rewritten packing or snapshot compares equal to the first.
// Every file is built in memory (the core driver, no backing store) and then written by
// write_image. Writing a file itself, HDF5 failed a full disk at its flush, kept the file open,
// and crashed at exit closing it again (SIGSEGV in H5F__close_cb): the image's I/O is ours.
//
// The core driver's buffer is handed over when the file closes (H5Pset_file_image_callbacks),
// not copied out with H5Fget_file_image: a checkpoint of 500,000 spheres then held its image
// twice (peak RSS 1,293 MB; 1,095 MB handed over; 862 MB when HDF5 wrote the file).
class Image {  // the bytes of a closed file, in the buffer the core driver built them in
 public:
  Image() = default;
  Image(unsigned char* buffer, size_t offset, size_t size) : buf_(buffer), offset_(offset), size_(size) {}
  Image(Image&& o) noexcept : buf_(o.buf_), offset_(o.offset_), size_(o.size_) { o.buf_ = nullptr; }
  Image& operator=(Image&& o) noexcept;
  Image(const Image&) = delete;
  Image& operator=(const Image&) = delete;
  ~Image();
  const unsigned char* data() const { return buf_ + offset_; }  // after the user block
  size_t size() const { return size_; }

 private:
  unsigned char* buf_ = nullptr;
  size_t offset_ = 0, size_ = 0;
};
class MemoryFile {
 public:
  // fcpl: the creation list (H5P_DEFAULT: untimed, as create_group's); throws on failure.
  explicit MemoryFile(hid_t fcpl = H5P_DEFAULT);
  MemoryFile(const MemoryFile&) = delete;
  MemoryFile& operator=(const MemoryFile&) = delete;
  ~MemoryFile();  // closes the file if image() did not
  operator hid_t() const { return id_; }
  // Closes the file; its bytes without the user block (H5Pset_userblock: the file's first
  // bytes, whatever the writer puts there). Throws if HDF5 fails.
  Image image();
  struct Handover;  // the callbacks' user data (io/silo_packing.cpp)

 private:
  hid_t id_ = -1;
  std::unique_ptr<Handover> handover_;
};
// Creates or truncates path, writes prefix (the user block, if any) and the image, and fsyncs
// them; on failure removes path and throws std::runtime_error naming it and the system's reason.
void write_image(const std::string& path, const std::string& prefix, const Image& image);
hid_t create_group(hid_t loc, const std::string& name);
void attr_str(hid_t loc, const std::string& name, const std::string& v);
void attr_num(hid_t loc, const std::string& name, double v);
std::string read_attr_str(hid_t loc, const std::string& name);
double read_attr_num(hid_t loc, const std::string& name);
// Dataset of rows x cols (cols == 1: one-dimensional). T: double, uint32_t, int32_t.
template <class T> void write(hid_t loc, const std::string& name, const T* data, size_t rows, size_t cols);
template <class T> std::vector<T> read(hid_t loc, const std::string& name);
}  // namespace granaria::io::h5
