// The settled packing: particles (id order) and their contact history, HDF5 (C API).
// Layout: attributes format = "granaria-packing", version = 1, dim, step, time, contact_law,
// bed_height_m; /particles/<field> (n); /contacts/pairs and /contacts/walls with datasets a, b
// (uint32) and one float64 dataset per history column (attribute "unit"), plus the attribute
// "columns" listing the column names in the law's order.
#include <fcntl.h>
#include <hdf5.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <numeric>
#include <stdexcept>
#include <unordered_map>

#include "engine/errors.hpp"
#include "io/silo.hpp"
#include "io/silo_h5.hpp"

namespace granaria::io {

namespace h5 {

void check(herr_t e, const std::string& what) {
  if (e < 0) throw InputError("HDF5: " + what + " failed");
}

namespace {
hid_t untimed(hid_t cls) {
  const hid_t pl = H5Pcreate(cls);
  check(pl, "H5Pcreate");
  check(H5Pset_obj_track_times(pl, 0), "H5Pset_obj_track_times");
  return pl;
}
}  // namespace

// The buffer the core driver allocates with these callbacks, and its size; at close it is
// kept, not freed.
struct MemoryFile::Handover {
  unsigned char* buffer = nullptr;
  size_t size = 0;
  unsigned char* kept = nullptr;
  size_t kept_size = 0;
};
namespace {
MemoryFile::Handover* handover(void* u) { return static_cast<MemoryFile::Handover*>(u); }
void* image_malloc(size_t n, H5FD_file_image_op_t, void* u) {
  void* p = std::malloc(n);
  if (p) handover(u)->buffer = static_cast<unsigned char*>(p), handover(u)->size = n;
  return p;
}
void* image_memcpy(void* d, const void* s, size_t n, H5FD_file_image_op_t, void*) { return std::memcpy(d, s, n); }
void* image_realloc(void* p, size_t n, H5FD_file_image_op_t, void* u) {
  void* q = std::realloc(p, n);
  if (q) handover(u)->buffer = static_cast<unsigned char*>(q), handover(u)->size = n;
  return q;
}
herr_t image_free(void* p, H5FD_file_image_op_t op, void* u) {
  MemoryFile::Handover* h = handover(u);
  if (op == H5FD_FILE_IMAGE_OP_FILE_CLOSE && p == h->buffer && !h->kept) {
    h->kept = h->buffer, h->kept_size = h->size;
  } else {
    std::free(p);
  }
  h->buffer = nullptr, h->size = 0;
  return 0;
}
void* udata_copy(void* u) { return u; }  // the property lists' copies share the one Handover
herr_t udata_free(void*) { return 0; }
}  // namespace

Image& Image::operator=(Image&& o) noexcept {
  if (this != &o) std::free(buf_), buf_ = o.buf_, offset_ = o.offset_, size_ = o.size_, o.buf_ = nullptr;
  return *this;
}
Image::~Image() { std::free(buf_); }

MemoryFile::MemoryFile(hid_t fcpl) : handover_(std::make_unique<Handover>()) {
  static std::atomic<unsigned> serial{0};  // core files are named; any unique name will do
  const hid_t own_fcpl = fcpl == H5P_DEFAULT ? untimed(H5P_FILE_CREATE) : -1;  // the root group's times
  const hid_t fapl = H5Pcreate(H5P_FILE_ACCESS);
  H5FD_file_image_callbacks_t cb{.image_malloc = image_malloc, .image_memcpy = image_memcpy,
                                 .image_realloc = image_realloc, .image_free = image_free,
                                 .udata_copy = udata_copy, .udata_free = udata_free,
                                 .udata = handover_.get()};
  // Strong close: H5Fclose closes every object left open (a write that threw), so the driver,
  // which holds the Handover's address, is gone when the Handover is.
  const bool set = fapl >= 0 && H5Pset_fapl_core(fapl, size_t(1) << 20, 0) >= 0 &&
                   H5Pset_fclose_degree(fapl, H5F_CLOSE_STRONG) >= 0 &&
                   H5Pset_file_image_callbacks(fapl, &cb) >= 0;
  const std::string name = "granaria-memory-" + std::to_string(serial++);
  if (set) id_ = H5Fcreate(name.c_str(), H5F_ACC_TRUNC, own_fcpl >= 0 ? own_fcpl : fcpl, fapl);
  if (fapl >= 0) H5Pclose(fapl);
  if (own_fcpl >= 0) H5Pclose(own_fcpl);
  if (id_ < 0) throw std::runtime_error("HDF5: cannot create a file in memory");
}
MemoryFile::~MemoryFile() {
  if (id_ >= 0) H5Fclose(id_);
  std::free(handover_->kept);
}
Image MemoryFile::image() {
  // The image is the file after its user block, to the end of its allocated space
  // (H5Fget_file_image's size); the buffer holds the user block's bytes before it.
  hsize_t ub = 0;
  const hid_t fcpl = H5Fget_create_plist(id_);
  const bool ub_ok = fcpl >= 0 && H5Pget_userblock(fcpl, &ub) >= 0;
  if (fcpl >= 0) H5Pclose(fcpl);
  const ssize_t n = ub_ok && H5Fflush(id_, H5F_SCOPE_GLOBAL) >= 0 ? H5Fget_file_image(id_, nullptr, 0) : -1;
  const bool closed = H5Fclose(id_) >= 0;  // in memory: no I/O to fail
  id_ = -1;
  Handover& h = *handover_;
  const size_t end = size_t(ub) + (n > 0 ? size_t(n) : 0);
  const bool whole = h.kept && h.kept_size >= end;  // the flush wrote to the allocated end
  Image img(whole ? h.kept : nullptr, size_t(ub), whole ? end - size_t(ub) : 0);
  if (whole) h.kept = nullptr;
  // The image starts with the superblock's signature.
  static const unsigned char sig[8] = {0x89, 'H', 'D', 'F', '\r', '\n', 0x1a, '\n'};
  if (n < 8 || !closed || !whole || !std::equal(sig, sig + 8, img.data()))
    throw std::runtime_error("HDF5: cannot take the image of a file built in memory");
  return img;
}
void write_image(const std::string& path, const std::string& prefix, const Image& image) {
  auto fail = [&](const char* what, int fd) {
    const std::string why = std::strerror(errno);
    if (fd >= 0) ::close(fd);
    std::error_code ec;
    if (!std::filesystem::is_directory(path, ec)) std::filesystem::remove(path, ec);  // ours, not a folder there
    throw std::runtime_error(std::string("cannot ") + what + " " + path + ": " + why);
  };
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) fail("create", -1);
  for (const auto& [p, size] : {std::pair{static_cast<const void*>(prefix.data()), prefix.size()},
                                 std::pair{static_cast<const void*>(image.data()), image.size()}})
    for (size_t done = 0; done < size;) {
      const ssize_t k = ::write(fd, static_cast<const char*>(p) + done, size - done);
      if (k < 0 && errno == EINTR) continue;
      if (k <= 0) fail("write", fd);
      done += size_t(k);
    }
  if (::fsync(fd) != 0) fail("sync", fd);
  if (::close(fd) != 0) fail("close", -1);
}
hid_t create_group(hid_t loc, const std::string& name) {
  const hid_t gcpl = untimed(H5P_GROUP_CREATE);
  const hid_t g = H5Gcreate2(loc, name.c_str(), H5P_DEFAULT, gcpl, H5P_DEFAULT);
  H5Pclose(gcpl);
  if (g < 0) throw InputError("HDF5: cannot create group " + name);
  return g;
}

void attr_str(hid_t loc, const std::string& name, const std::string& v) {
  hid_t t = H5Tcopy(H5T_C_S1);
  H5Tset_size(t, std::max<size_t>(1, v.size()));
  hid_t sp = H5Screate(H5S_SCALAR);
  hid_t a = H5Acreate2(loc, name.c_str(), t, sp, H5P_DEFAULT, H5P_DEFAULT);
  check(H5Awrite(a, t, v.c_str()), "write attribute " + name);
  H5Aclose(a), H5Sclose(sp), H5Tclose(t);
}
void attr_num(hid_t loc, const std::string& name, double v) {
  hid_t sp = H5Screate(H5S_SCALAR);
  hid_t a = H5Acreate2(loc, name.c_str(), H5T_NATIVE_DOUBLE, sp, H5P_DEFAULT, H5P_DEFAULT);
  check(H5Awrite(a, H5T_NATIVE_DOUBLE, &v), "write attribute " + name);
  H5Aclose(a), H5Sclose(sp);
}
std::string read_attr_str(hid_t loc, const std::string& name) {
  if (H5Aexists(loc, name.c_str()) <= 0) return "";
  hid_t a = H5Aopen(loc, name.c_str(), H5P_DEFAULT);
  hid_t t = H5Aget_type(a);
  const size_t n = H5Tget_size(t);
  std::string s(n, '\0');
  hid_t mt = H5Tcopy(H5T_C_S1);
  H5Tset_size(mt, n);
  check(H5Aread(a, mt, s.data()), "read attribute " + name);
  H5Tclose(mt), H5Tclose(t), H5Aclose(a);
  s.erase(std::find(s.begin(), s.end(), '\0'), s.end());
  return s;
}
double read_attr_num(hid_t loc, const std::string& name) {
  if (H5Aexists(loc, name.c_str()) <= 0) throw InputError("HDF5: attribute " + name + " missing");
  hid_t a = H5Aopen(loc, name.c_str(), H5P_DEFAULT);
  double v = 0;
  check(H5Aread(a, H5T_NATIVE_DOUBLE, &v), "read attribute " + name);
  H5Aclose(a);
  return v;
}

template <class T> hid_t native();
template <> hid_t native<double>() { return H5T_NATIVE_DOUBLE; }
template <> hid_t native<uint32_t>() { return H5T_NATIVE_UINT32; }
template <> hid_t native<int32_t>() { return H5T_NATIVE_INT32; }

template <class T>
void write(hid_t loc, const std::string& name, const T* data, size_t rows, size_t cols) {
  hsize_t dims[2] = {rows, cols};
  hid_t sp = H5Screate_simple(cols > 1 ? 2 : 1, dims, nullptr);
  const hid_t dcpl = untimed(H5P_DATASET_CREATE);
  hid_t d = H5Dcreate2(loc, name.c_str(), native<T>(), sp, H5P_DEFAULT, dcpl, H5P_DEFAULT);
  H5Pclose(dcpl);
  if (d < 0) throw InputError("HDF5: cannot create dataset " + name);
  if (rows * cols > 0) check(H5Dwrite(d, native<T>(), H5S_ALL, H5S_ALL, H5P_DEFAULT, data), "write " + name);
  H5Dclose(d), H5Sclose(sp);
}
template void write<double>(hid_t, const std::string&, const double*, size_t, size_t);
template void write<uint32_t>(hid_t, const std::string&, const uint32_t*, size_t, size_t);
template void write<int32_t>(hid_t, const std::string&, const int32_t*, size_t, size_t);

template <class T> std::vector<T> read(hid_t loc, const std::string& name) {
  hid_t d = H5Dopen2(loc, name.c_str(), H5P_DEFAULT);
  if (d < 0) throw InputError("HDF5: dataset " + name + " missing");
  hid_t sp = H5Dget_space(d);
  const hssize_t n = H5Sget_simple_extent_npoints(sp);
  std::vector<T> v(size_t(std::max<hssize_t>(n, 0)));
  if (n > 0) check(H5Dread(d, native<T>(), H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data()), "read " + name);
  H5Sclose(sp), H5Dclose(d);
  return v;
}
template std::vector<double> read<double>(hid_t, const std::string&);
template std::vector<uint32_t> read<uint32_t>(hid_t, const std::string&);
template std::vector<int32_t> read<int32_t>(hid_t, const std::string&);

}  // namespace h5

namespace {

void write_contacts(hid_t g, const ContactState& c) {
  h5::write(g, "a", c.a.data(), c.a.size(), 1);
  h5::write(g, "b", c.b.data(), c.b.size(), 1);
  std::string names;
  for (const auto& col : c.columns) {
    names += (names.empty() ? "" : ",") + col.name;
    h5::write(g, col.name, col.values.data(), col.values.size(), 1);
    hid_t d = H5Dopen2(g, col.name.c_str(), H5P_DEFAULT);
    h5::attr_str(d, "unit", col.unit);
    H5Dclose(d);
  }
  h5::attr_str(g, "columns", names);
}

ContactState read_contacts(hid_t g) {
  ContactState c;
  c.a = h5::read<uint32_t>(g, "a");
  c.b = h5::read<uint32_t>(g, "b");
  const std::string names = h5::read_attr_str(g, "columns");
  size_t p = 0;
  while (p < names.size()) {
    size_t q = names.find(',', p);
    if (q == std::string::npos) q = names.size();
    const std::string n = names.substr(p, q - p);
    ContactState::Column col{n, "", h5::read<double>(g, n)};
    hid_t d = H5Dopen2(g, n.c_str(), H5P_DEFAULT);
    col.unit = h5::read_attr_str(d, "unit");
    H5Dclose(d);
    c.columns.push_back(std::move(col));
    p = q + 1;
  }
  return c;
}

}  // namespace

double bed_height(const ParticleStore& P, double floor_y, double x_lo, double x_hi) {
  if (P.size() == 0) return 0;
  double rmax = 0;
  for (double r : P.radius) rmax = std::max(rmax, r);
  const long nb = std::max<long>(1, long((x_hi - x_lo) / (4 * rmax)));
  std::vector<double> top(size_t(nb), -INFINITY);
  for (size_t k = 0; k < P.size(); ++k) {
    if (P.y[k] < floor_y) continue;
    const long b = std::clamp<long>(long((P.x[k] - x_lo) / (x_hi - x_lo) * nb), 0, nb - 1);
    top[size_t(b)] = std::max(top[size_t(b)], P.y[k] + P.radius[k]);
  }
  double s = 0;
  long n = 0;
  for (double t : top)
    if (std::isfinite(t)) s += t - floor_y, ++n;
  return n ? s / double(n) : 0.0;
}

void save_packing(const std::string& path, const Simulation& sim, double bed_height_m) {
  const ParticleStore& P = sim.particles();
  std::vector<size_t> order(P.size());
  std::iota(order.begin(), order.end(), size_t(0));
  std::sort(order.begin(), order.end(), [&](size_t a, size_t b) { return P.id[a] < P.id[b]; });
  const std::string tmp = path + ".tmp";
  h5::MemoryFile f;
  h5::attr_str(f, "format", "granaria-packing");
  h5::attr_num(f, "version", 1);
  h5::attr_num(f, "dim", sim.scene().dim);
  h5::attr_num(f, "step", double(sim.step()));
  h5::attr_num(f, "time", sim.time());
  h5::attr_num(f, "bed_height_m", bed_height_m);
  h5::attr_str(f, "contact_law", sim.law_name());
  hid_t g = h5::create_group(f, "particles");
  auto put = [&](const char* name, const auto& v) {
    using T = typename std::decay_t<decltype(v)>::value_type;
    std::vector<T> o(order.size());
    for (size_t k = 0; k < order.size(); ++k) o[k] = v[order[k]];
    h5::write(g, name, o.data(), o.size(), 1);
  };
  put("id", P.id), put("x", P.x), put("y", P.y), put("z", P.z);
  put("vx", P.vx), put("vy", P.vy), put("vz", P.vz);
  put("wx", P.wx), put("wy", P.wy), put("wz", P.wz);
  put("radius", P.radius), put("group", P.group), put("material", P.material);
  H5Gclose(g);
  hid_t c = h5::create_group(f, "contacts");
  hid_t cp = h5::create_group(c, "pairs");
  write_contacts(cp, sim.export_contacts(false));
  H5Gclose(cp);
  hid_t cw = h5::create_group(c, "walls");
  write_contacts(cw, sim.export_contacts(true));
  H5Gclose(cw), H5Gclose(c);
  const h5::Image img = f.image();
  try {
    h5::write_image(tmp, "", img);
  } catch (const std::runtime_error& e) {
    throw std::runtime_error(std::string("packing file: ") + e.what());  // I/O: exit 1
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0)
    throw std::runtime_error("cannot rename " + tmp + ": " + std::strerror(errno));
}

Packing load_packing(const std::string& path) {
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (f < 0) throw InputError("cannot open packing file '" + path + "'");
  Packing p;
  try {
    if (h5::read_attr_str(f, "format") != "granaria-packing")
      throw InputError("'" + path + "' is not a granaria packing (attribute format)");
    if (h5::read_attr_num(f, "version") != 1)
      throw InputError("'" + path + "': packing format version is not 1");
    p.dim = int(h5::read_attr_num(f, "dim"));
    p.step = uint64_t(h5::read_attr_num(f, "step"));
    p.time = h5::read_attr_num(f, "time");
    p.bed_height_m = h5::read_attr_num(f, "bed_height_m");
    p.contact_law = h5::read_attr_str(f, "contact_law");
    hid_t g = H5Gopen2(f, "particles", H5P_DEFAULT);
    if (g < 0) throw InputError("'" + path + "': group /particles missing");
    p.id = h5::read<uint32_t>(g, "id");
    p.x = h5::read<double>(g, "x"), p.y = h5::read<double>(g, "y"), p.z = h5::read<double>(g, "z");
    p.vx = h5::read<double>(g, "vx"), p.vy = h5::read<double>(g, "vy"), p.vz = h5::read<double>(g, "vz");
    p.wx = h5::read<double>(g, "wx"), p.wy = h5::read<double>(g, "wy"), p.wz = h5::read<double>(g, "wz");
    p.radius = h5::read<double>(g, "radius");
    p.group = h5::read<int32_t>(g, "group");
    p.material = h5::read<int32_t>(g, "material");
    H5Gclose(g);
    hid_t cp = H5Gopen2(f, "contacts/pairs", H5P_DEFAULT);
    hid_t cw = H5Gopen2(f, "contacts/walls", H5P_DEFAULT);
    if (cp < 0 || cw < 0) throw InputError("'" + path + "': /contacts/pairs or /contacts/walls missing");
    p.pairs = read_contacts(cp);
    p.walls = read_contacts(cw);
    H5Gclose(cp), H5Gclose(cw);
  } catch (...) {
    H5Fclose(f);
    throw;
  }
  H5Fclose(f);
  const size_t n = p.id.size();
  for (auto* v : {&p.x, &p.y, &p.z, &p.vx, &p.vy, &p.vz, &p.wx, &p.wy, &p.wz, &p.radius})
    if (v->size() != n) throw InputError("'" + path + "': particle arrays differ in length");
  if (p.group.size() != n || p.material.size() != n)
    throw InputError("'" + path + "': particle arrays differ in length");
  return p;
}

std::vector<std::string> import_packing_contacts(Simulation& sim, const Packing& p) {
  // The simulation created the packing's particles in packing order: store id = position.
  std::unordered_map<uint32_t, uint32_t> remap;
  remap.reserve(p.id.size());
  for (size_t k = 0; k < p.id.size(); ++k) remap[p.id[k]] = uint32_t(k);
  std::vector<std::string> defaulted;
  for (int walls = 0; walls < 2; ++walls) {
    const ContactState& src = walls ? p.walls : p.pairs;
    ContactState want = sim.export_contacts(walls);  // for the law's column names and units
    ContactState dst;
    dst.a.reserve(src.a.size()), dst.b.reserve(src.a.size());
    std::vector<size_t> rows;
    for (size_t k = 0; k < src.a.size(); ++k) {
      const auto ia = remap.find(src.a[k]);
      if (ia == remap.end()) continue;
      uint32_t b = src.b[k];
      if (!walls) {
        const auto ib = remap.find(src.b[k]);
        if (ib == remap.end()) continue;
        b = ib->second;
      } else if (b >= sim.scene().walls.size()) {
        continue;
      }
      // Packing ids are stored ascending and map to ascending positions, so a pair keeps
      // a < b and its history's orientation (vectors act on the lower id).
      const uint32_t a = ia->second;
      dst.a.push_back(a), dst.b.push_back(b), rows.push_back(k);
    }
    for (const auto& col : want.columns) {
      ContactState::Column c{col.name, col.unit, std::vector<double>(rows.size(), col.virgin), col.virgin};
      const auto it = std::find_if(src.columns.begin(), src.columns.end(),
                                   [&](const auto& s) { return s.name == col.name; });
      if (it == src.columns.end()) {
        if (!rows.empty() &&
            std::find(defaulted.begin(), defaulted.end(), col.name) == defaulted.end())
          defaulted.push_back(col.name);
      } else {
        for (size_t r = 0; r < rows.size(); ++r) c.values[r] = it->values[rows[r]];
      }
      dst.columns.push_back(std::move(c));
    }
    sim.import_contacts(walls, dst);
  }
  return defaulted;
}

}  // namespace granaria::io
