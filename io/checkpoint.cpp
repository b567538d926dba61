// Restart checkpoints: writing, verification, resume (io/checkpoint.hpp,
// docs/checkpoint-format.md).
#include "io/checkpoint.hpp"

#include <fcntl.h>
#include <hdf5.h>
#include <omp.h>
#include <openssl/evp.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <map>
#include <optional>
#include <regex>
#include <set>
#include <sstream>
#include <thread>
#include <toml++/toml.h>

#include "engine/errors.hpp"
#include "io/silo_h5.hpp"

namespace fs = std::filesystem;

namespace granaria::io {
namespace {

// ---- small helpers ------------------------------------------------------------------------

constexpr size_t kUserBlock = 512;  // HDF5 user block holding the file header (power of 2)
constexpr const char* kHeaderMagic = "GRANARIA-CHECKPOINT-HEADER 1\n";

// SHA-256 through libcrypto (SHA-NI / AVX2: ~1.5 GB/s against ~0.1 GB/s for the portable
// engine/sha256.cpp, which made hashing 2/3 of a 5000-particle checkpoint's write time). Same
// interface as granaria::Sha256; the digests are the standard SHA-256, identical.
class Sha256 {
 public:
  Sha256() : ctx_(EVP_MD_CTX_new()) {
    if (!ctx_ || EVP_DigestInit_ex(ctx_, EVP_sha256(), nullptr) != 1)
      throw std::runtime_error("libcrypto: cannot initialise SHA-256");
  }
  ~Sha256() { EVP_MD_CTX_free(ctx_); }
  Sha256(const Sha256&) = delete;
  Sha256& operator=(const Sha256&) = delete;
  void update(const void* data, size_t len) { EVP_DigestUpdate(ctx_, data, len); }
  std::string hex() {
    unsigned char md[EVP_MAX_MD_SIZE];
    unsigned int n = 0;
    EVP_DigestFinal_ex(ctx_, md, &n);
    static const char* digits = "0123456789abcdef";
    std::string s;
    for (unsigned int i = 0; i < n; ++i) s += digits[md[i] >> 4], s += digits[md[i] & 15];
    return s;
  }

 private:
  EVP_MD_CTX* ctx_;
};

std::string sha256_hex(const std::string& s) {
  Sha256 h;
  h.update(s.data(), s.size());
  return h.hex();
}

double now_s() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

std::string utc_now() {
  const std::time_t t = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char b[32];
  std::strftime(b, sizeof b, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return b;
}

void hdf5_quiet() {
  static const bool once = [] {
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);  // errors become return codes, no stderr noise
    return true;
  }();
  (void)once;
}

// Owner of one HDF5 identifier.
class Hid {
 public:
  Hid() = default;
  Hid(hid_t id, herr_t (*close)(hid_t)) : id_(id), close_(close) {}
  Hid(const Hid&) = delete;
  Hid& operator=(const Hid&) = delete;
  Hid(Hid&& o) noexcept : id_(o.id_), close_(o.close_) { o.id_ = -1; }
  Hid& operator=(Hid&& o) noexcept {
    if (this != &o) reset(), id_ = o.id_, close_ = o.close_, o.id_ = -1;
    return *this;
  }
  ~Hid() { reset(); }
  void reset() {
    if (id_ >= 0 && close_) close_(id_);
    id_ = -1;
  }
  hid_t get() const { return id_; }
  hid_t release() {
    const hid_t i = id_;
    id_ = -1;
    return i;
  }
  bool ok() const { return id_ >= 0; }
  operator hid_t() const { return id_; }

 private:
  hid_t id_ = -1;
  herr_t (*close_)(hid_t) = nullptr;
};

// Element types of the format: tag, file type (little-endian standard), memory type.
template <class T> struct Ty;
template <> struct Ty<double> {
  static constexpr const char* tag = "f64";
  static hid_t file() { return H5T_IEEE_F64LE; }
  static hid_t mem() { return H5T_NATIVE_DOUBLE; }
};
template <> struct Ty<uint32_t> {
  static constexpr const char* tag = "u32";
  static hid_t file() { return H5T_STD_U32LE; }
  static hid_t mem() { return H5T_NATIVE_UINT32; }
};
template <> struct Ty<int32_t> {
  static constexpr const char* tag = "i32";
  static hid_t file() { return H5T_STD_I32LE; }
  static hid_t mem() { return H5T_NATIVE_INT32; }
};
template <> struct Ty<uint64_t> {
  static constexpr const char* tag = "u64";
  static hid_t file() { return H5T_STD_U64LE; }
  static hid_t mem() { return H5T_NATIVE_UINT64; }
};
template <> struct Ty<uint8_t> {
  static constexpr const char* tag = "u8";
  static hid_t file() { return H5T_STD_U8LE; }
  static hid_t mem() { return H5T_NATIVE_UINT8; }
};

// Unit of each particle array (ParticleStore::for_each_field names).
std::string particle_unit(std::string_view f) {
  static const std::map<std::string, std::string, std::less<>> u = {
      {"id", "1"},     {"x", "m"},      {"y", "m"},      {"z", "m"},           {"vx", "m/s"},
      {"vy", "m/s"},   {"vz", "m/s"},   {"wx", "rad/s"}, {"wy", "rad/s"},      {"wz", "rad/s"},
      {"fx", "N"},     {"fy", "N"},     {"fz", "N"},     {"tx", "N m"},        {"ty", "N m"},
      {"tz", "N m"},   {"radius", "m"}, {"mass", "kg"},  {"inertia", "kg m^2"}, {"material", "1"},
      {"group", "1"}};
  const auto it = u.find(f);
  return it == u.end() ? "" : it->second;
}

// A dataset to write: its bytes are hashed in path order into the dataset checksum.
struct Out {
  std::string path, tag, unit;
  hid_t file_type = -1, mem_type = -1;
  const void* data = nullptr;
  size_t count = 0;     // elements (bytes for strings)
  size_t elem = 0;      // bytes per element
  bool string = false;  // scalar fixed-length string
};

template <class T>
Out out_array(std::string path, const std::vector<T>& v, std::string unit) {
  Out o;
  o.path = std::move(path), o.tag = Ty<T>::tag, o.unit = std::move(unit);
  o.file_type = Ty<T>::file(), o.mem_type = Ty<T>::mem();
  o.data = v.data(), o.count = v.size(), o.elem = sizeof(T);
  return o;
}

void hash_entry(Sha256& h, const std::string& path, const std::string& tag, uint64_t count,
                const void* data, size_t bytes) {
  h.update(path.data(), path.size());
  h.update("\0", 1);
  h.update(tag.data(), tag.size());
  h.update("\0", 1);
  h.update(&count, sizeof count);
  if (bytes) h.update(data, bytes);
}

void check_name(const std::string& what, const std::string& n) {
  if (n.empty() || n == "." || n == ".." || n.find_first_of("/,\n") != std::string::npos)
    throw std::runtime_error(what + " '" + n + "' cannot be stored in a checkpoint (empty, or holds / , or a newline)");
}

std::string join(const std::vector<std::string>& v, const std::string& sep) {
  std::string s;
  for (size_t i = 0; i < v.size(); ++i) s += (i ? sep : "") + v[i];
  return s;
}

std::vector<std::string> split(const std::string& s, char sep) {
  std::vector<std::string> out;
  if (s.empty()) return out;
  std::stringstream ss(s);
  for (std::string p; std::getline(ss, p, sep);) out.push_back(p);
  return out;
}

void write_string_attr(hid_t obj, const char* name, const std::string& v) {
  Hid type(H5Tcopy(H5T_C_S1), H5Tclose);
  H5Tset_size(type, std::max<size_t>(v.size(), 1));
  H5Tset_strpad(type, H5T_STR_NULLPAD);
  Hid space(H5Screate(H5S_SCALAR), H5Sclose);
  Hid a(H5Acreate2(obj, name, type, space, H5P_DEFAULT, H5P_DEFAULT), H5Aclose);
  std::string buf = v.empty() ? std::string(1, '\0') : v;
  if (!a.ok() || H5Awrite(a, type, buf.data()) < 0)
    throw std::runtime_error(std::string("cannot write attribute ") + name);
}

template <class T> void write_num_attr(hid_t obj, const char* name, T v) {
  Hid space(H5Screate(H5S_SCALAR), H5Sclose);
  Hid a(H5Acreate2(obj, name, Ty<T>::file(), space, H5P_DEFAULT, H5P_DEFAULT), H5Aclose);
  if (!a.ok() || H5Awrite(a, Ty<T>::mem(), &v) < 0)
    throw std::runtime_error(std::string("cannot write attribute ") + name);
}

std::optional<std::string> read_string_attr(hid_t obj, const char* name) {
  if (H5Aexists(obj, name) <= 0) return std::nullopt;
  Hid a(H5Aopen(obj, name, H5P_DEFAULT), H5Aclose);
  if (!a.ok()) return std::nullopt;
  Hid ft(H5Aget_type(a), H5Tclose);
  if (H5Tget_class(ft) != H5T_STRING || H5Tis_variable_str(ft) > 0) return std::nullopt;
  const size_t n = H5Tget_size(ft);
  if (n == 0 || n > (1u << 20)) return std::nullopt;
  Hid mt(H5Tcopy(H5T_C_S1), H5Tclose);
  H5Tset_size(mt, n);
  H5Tset_strpad(mt, H5T_STR_NULLPAD);
  std::string buf(n, '\0');
  if (H5Aread(a, mt, buf.data()) < 0) return std::nullopt;
  while (!buf.empty() && buf.back() == '\0') buf.pop_back();
  return buf;
}

template <class T> std::optional<T> read_num_attr(hid_t obj, const char* name) {
  if (H5Aexists(obj, name) <= 0) return std::nullopt;
  Hid a(H5Aopen(obj, name, H5P_DEFAULT), H5Aclose);
  if (!a.ok()) return std::nullopt;
  Hid ft(H5Aget_type(a), H5Tclose);
  Hid sp(H5Aget_space(a), H5Sclose);
  const H5T_class_t want = std::is_floating_point_v<T> ? H5T_FLOAT : H5T_INTEGER;
  if (H5Tget_class(ft) != want || H5Sget_simple_extent_npoints(sp) != 1) return std::nullopt;
  T v{};
  if (H5Aread(a, Ty<T>::mem(), &v) < 0) return std::nullopt;
  return v;
}

void fsync_path(const fs::path& p, bool dir) {
  const int fd = ::open(p.c_str(), dir ? (O_RDONLY | O_DIRECTORY) : O_RDONLY);
  if (fd < 0) return;
  ::fsync(fd);
  ::close(fd);
}

// ---- the file header in the user block -------------------------------------------------------

struct Header {
  uint64_t length = 0;
  std::string sha256;
};

// SHA-256 of bytes [kUserBlock, size) of an open file.
std::string hash_body(int fd, uint64_t size) {
  Sha256 h;
  std::vector<char> buf(1 << 20);
  uint64_t off = kUserBlock;
  while (off < size) {
    const size_t want = size_t(std::min<uint64_t>(buf.size(), size - off));
    const ssize_t got = ::pread(fd, buf.data(), want, off_t(off));
    if (got <= 0) throw std::runtime_error("read error");
    h.update(buf.data(), size_t(got));
    off += uint64_t(got);
  }
  return h.hex();
}

// The header in the user block: the file's length and the SHA-256 of the rest.
std::string header_text(uint64_t size, const std::string& body_sha256) {
  std::string hdr = std::string(kHeaderMagic) + "length " + std::to_string(size) + "\nsha256 " + body_sha256 + "\n";
  hdr.resize(kUserBlock, '\0');
  return hdr;
}

// Writes the header into the user block of a closed HDF5 file and fsyncs it.
void seal(const std::string& path) {
  const int fd = ::open(path.c_str(), O_RDWR);
  if (fd < 0) throw std::runtime_error("cannot open " + path + " to seal it");
  struct stat st {};
  ::fstat(fd, &st);
  const uint64_t size = uint64_t(st.st_size);
  std::string hdr;
  try {
    hdr = header_text(size, hash_body(fd, size));
  } catch (...) {
    ::close(fd);
    throw;
  }
  const bool ok = ::pwrite(fd, hdr.data(), hdr.size(), 0) == ssize_t(hdr.size()) && ::fsync(fd) == 0;
  ::close(fd);
  if (!ok) throw std::runtime_error("cannot write the header of " + path);
}

// Verifies the header before any HDF5 parsing; throws InputError(path: reason).
void verify_header(const std::string& path) {
  auto fail = [&](const std::string& why) { throw InputError(path + ": " + why); };
  struct Fd {
    int fd;
    ~Fd() {
      if (fd >= 0) ::close(fd);
    }
  } f{::open(path.c_str(), O_RDONLY)};
  if (f.fd < 0) fail(std::string("cannot open: ") + std::strerror(errno));
  struct stat st {};
  ::fstat(f.fd, &st);
  const uint64_t size = uint64_t(st.st_size);
  std::string hdr(kUserBlock, '\0');
  const ssize_t got = size >= kUserBlock ? ::pread(f.fd, hdr.data(), kUserBlock, 0) : -1;
  if (got != ssize_t(kUserBlock) || hdr.compare(0, std::strlen(kHeaderMagic), kHeaderMagic) != 0) {
    hdf5_quiet();
    if (H5Fis_hdf5(path.c_str()) > 0)
      fail("is an HDF5 file but not a Granaria checkpoint (no checkpoint header in its user block)");
    fail("not an HDF5 file (no HDF5 signature; " + std::to_string(size) + " bytes)");
  }
  Header h;
  std::istringstream in(hdr.substr(std::strlen(kHeaderMagic)));
  std::string key;
  in >> key >> h.length;
  if (!in || key != "length") fail("damaged checkpoint header (no length)");
  in >> key >> h.sha256;
  if (!in || key != "sha256" || h.sha256.size() != 64) fail("damaged checkpoint header (no sha256)");
  if (size < h.length)
    fail("truncated: " + std::to_string(size) + " bytes, the header records " +
         std::to_string(h.length));
  if (size > h.length)
    fail("has " + std::to_string(size - h.length) + " bytes beyond the recorded length " +
         std::to_string(h.length));
  std::string body;
  try {
    body = hash_body(f.fd, size);
  } catch (...) {
    fail("read error");
  }
  if (body != h.sha256)
    fail("corrupt: the SHA-256 of the file body is " + body.substr(0, 16) +
         "..., the header records " + h.sha256.substr(0, 16) + "... (bytes changed on disk)");
}

// ---- reading datasets --------------------------------------------------------------------------

struct Blob {
  std::string tag, unit;
  uint64_t count = 0;
  std::vector<unsigned char> bytes;
  bool used = false;
};

struct VisitState {
  std::map<std::string, Blob>* out;
  uint64_t file_size;
  std::string error;
};

bool type_tag(hid_t ft, std::string& tag, Hid& mem) {
  const H5T_class_t cls = H5Tget_class(ft);
  const size_t sz = H5Tget_size(ft);
  if (cls == H5T_FLOAT && (sz == 4 || sz == 8)) {
    tag = sz == 8 ? "f64" : "f32";
    mem = Hid(H5Tcopy(sz == 8 ? H5T_NATIVE_DOUBLE : H5T_NATIVE_FLOAT), H5Tclose);
    return true;
  }
  if (cls == H5T_INTEGER && (sz == 1 || sz == 2 || sz == 4 || sz == 8)) {
    const bool sgn = H5Tget_sign(ft) == H5T_SGN_2;
    tag = std::string(sgn ? "i" : "u") + std::to_string(sz * 8);
    hid_t m = sz == 1 ? (sgn ? H5T_NATIVE_INT8 : H5T_NATIVE_UINT8)
              : sz == 2 ? (sgn ? H5T_NATIVE_INT16 : H5T_NATIVE_UINT16)
              : sz == 4 ? (sgn ? H5T_NATIVE_INT32 : H5T_NATIVE_UINT32)
                        : (sgn ? H5T_NATIVE_INT64 : H5T_NATIVE_UINT64);
    mem = Hid(H5Tcopy(m), H5Tclose);
    return true;
  }
  return false;
}

herr_t visit_link(hid_t g, const char* name, const H5L_info_t*, void* data) {
  auto& vs = *static_cast<VisitState*>(data);
  const std::string path = std::string("/") + name;
  Hid obj(H5Oopen(g, name, H5P_DEFAULT), H5Oclose);
  if (!obj.ok()) {
    vs.error = "cannot open object " + path;
    return -1;
  }
  if (H5Iget_type(obj) != H5I_DATASET) return 0;
  Hid ft(H5Dget_type(obj), H5Tclose);
  Hid sp(H5Dget_space(obj), H5Sclose);
  const int rank = H5Sget_simple_extent_ndims(sp);
  const hssize_t npts = H5Sget_simple_extent_npoints(sp);
  Blob b;
  if (auto u = read_string_attr(obj, "unit")) b.unit = *u;
  if (rank < 0 || npts < 0) {
    vs.error = "dataset " + path + " has an unreadable shape";
    return -1;
  }
  if (H5Tget_class(ft) == H5T_STRING) {
    if (H5Tis_variable_str(ft) > 0 || rank != 0) {
      vs.error = "dataset " + path + " is not a scalar fixed-length string";
      return -1;
    }
    const size_t n = H5Tget_size(ft);
    if (n > vs.file_size) {
      vs.error = "dataset " + path + " claims more bytes than the file holds";
      return -1;
    }
    Hid mt(H5Tcopy(H5T_C_S1), H5Tclose);
    H5Tset_size(mt, n);
    H5Tset_strpad(mt, H5T_STR_NULLPAD);
    b.bytes.resize(n);
    if (H5Dread(obj, mt, H5S_ALL, H5S_ALL, H5P_DEFAULT, b.bytes.data()) < 0) {
      vs.error = "cannot read dataset " + path;
      return -1;
    }
    while (!b.bytes.empty() && b.bytes.back() == 0) b.bytes.pop_back();
    b.tag = "str";
    b.count = b.bytes.size();
  } else {
    Hid mem;
    if (!type_tag(ft, b.tag, mem)) {
      vs.error = "dataset " + path + " has an unsupported element type";
      return -1;
    }
    if (rank != 1) {
      vs.error = "dataset " + path + " has rank " + std::to_string(rank) + ", expected 1";
      return -1;
    }
    const size_t esz = H5Tget_size(mem);
    const uint64_t bytes = uint64_t(npts) * esz;
    // Contiguous, uncompressed: the stored bytes must cover the shape and fit in the file.
    if (bytes > vs.file_size || H5Dget_storage_size(obj) < bytes) {
      vs.error = "dataset " + path + " holds fewer bytes than its shape (" + std::to_string(npts) +
                 " elements) needs";
      return -1;
    }
    b.count = uint64_t(npts);
    b.bytes.resize(size_t(bytes));
    if (npts > 0 && H5Dread(obj, mem, H5S_ALL, H5S_ALL, H5P_DEFAULT, b.bytes.data()) < 0) {
      vs.error = "cannot read dataset " + path;
      return -1;
    }
  }
  (*vs.out)[path] = std::move(b);
  return 0;
}

// ---- config comparison -------------------------------------------------------------------------

void flatten(const toml::node& n, const std::string& key, std::map<std::string, std::string>& out) {
  if (auto* t = n.as_table()) {
    if (t->empty()) out[key] = "{}";
    for (auto&& [k, v] : *t) flatten(v, key.empty() ? std::string(k.str()) : key + "." + std::string(k.str()), out);
    return;
  }
  if (auto* a = n.as_array()) {
    if (a->empty()) out[key] = "[]";
    for (size_t i = 0; i < a->size(); ++i) flatten(*a->get(i), key + "[" + std::to_string(i) + "]", out);
    return;
  }
  std::ostringstream o;
  o << int(n.type()) << ":";
  n.visit([&](auto&& v) { o << v; });
  out[key] = o.str();
}

bool physics_neutral(const std::string& k) {
  // contact.neighbour_skin_fraction changes how pairs are found, not which (same bits).
  static const std::set<std::string> keys = {"run.steps", "run.threads", "run.progress_interval_s",
                                             "run.min_particles_per_thread",
                                             "run.output_dir", "run.name", "checkpoint",
                                             "contact.neighbour_skin_fraction"};
  return keys.count(k) || k.rfind("checkpoint.", 0) == 0;
}

std::map<std::string, std::string> flat_config(const std::string& text, const std::string& what) {
  toml::table t;
  try {
    t = toml::parse(text, what);
  } catch (const toml::parse_error& e) {
    throw InputError(what + ": TOML syntax error: " + std::string(e.description()));
  }
  std::map<std::string, std::string> m;
  flatten(t, "", m);
  return m;
}

bool test_pause() {
  const char* e = std::getenv("GRANARIA_TEST_PAUSE_IN_CHECKPOINT_WRITE");
  if (!e || !*e) return false;
  const double s = std::atof(e);
  if (s > 0) std::this_thread::sleep_for(std::chrono::duration<double>(s));
  return true;
}

volatile std::sig_atomic_t g_stop = 0;
extern "C" void on_stop_signal(int s) { g_stop = s; }

}  // namespace

// ---- paths -----------------------------------------------------------------------------------

std::string checkpoint_dir(const std::string& run_dir) {
  return (fs::path(run_dir) / "checkpoints").string();
}

std::string checkpoint_file_name(uint64_t step) {
  char b[48];
  std::snprintf(b, sizeof b, "ckpt_%012llu.h5", static_cast<unsigned long long>(step));
  return b;
}

std::vector<std::string> list_checkpoints(const std::string& run_dir) {
  std::vector<std::pair<uint64_t, std::string>> found;
  const fs::path d = checkpoint_dir(run_dir);
  std::error_code ec;
  if (!fs::is_directory(d, ec)) return {};
  static const std::regex re(R"(ckpt_([0-9]{1,20})\.h5)");
  for (const auto& e : fs::directory_iterator(d, ec)) {
    std::smatch m;
    const std::string n = e.path().filename().string();
    if (e.is_regular_file(ec) && std::regex_match(n, m, re))
      found.emplace_back(std::strtoull(m[1].str().c_str(), nullptr, 10), e.path().string());
  }
  std::sort(found.begin(), found.end(), [](auto& a, auto& b) { return a.first > b.first; });
  std::vector<std::string> out;
  for (auto& f : found) out.push_back(f.second);
  return out;
}

// ---- writing -------------------------------------------------------------------------------------

std::string write_checkpoint(const std::string& run_dir, const Simulation& sim,
                             const RunConfig& rc,
                             const std::vector<std::unique_ptr<Recorder>>& recorders, int keep,
                             uint64_t end_step) {
  hdf5_quiet();
  const fs::path dir = checkpoint_dir(run_dir);
  fs::create_directories(dir);
  const fs::path final_path = dir / checkpoint_file_name(sim.step());
  const std::string tmp = final_path.string() + ".tmp";
  std::error_code ec;
  fs::remove(tmp, ec);

  // Gather every dataset (pointers into live or exported data).
  const ParticleStore& P = sim.particles();
  const uint64_t step = sim.step();
  const std::vector<uint64_t> step_v{step};
  const std::vector<double> time_v{sim.time()}, dt_v{sim.dt()};
  const ContactState pc = sim.export_contacts(false), wc = sim.export_contacts(true);
  std::vector<uint8_t> walls(sim.scene().walls.size());
  for (size_t w = 0; w < walls.size(); ++w) walls[w] = sim.wall_enabled(w) ? 1 : 0;
  std::vector<std::pair<std::string, std::vector<NamedArray>>> rec;
  for (const auto& r : recorders) {
    check_name("recorder name", r->name());
    rec.emplace_back(r->name(), r->state());
    for (const auto& a : rec.back().second) check_name("recorder '" + r->name() + "' array", a.name);
  }

  std::vector<Out> outs;
  outs.push_back(out_array("/clock/step", step_v, "1"));
  outs.push_back(out_array("/clock/time", time_v, "s"));
  outs.push_back(out_array("/clock/dt", dt_v, "s"));
  {
    Out o;
    o.path = "/config/text", o.tag = "str", o.unit = "TOML", o.string = true;
    o.data = rc.resolved_toml.data(), o.count = rc.resolved_toml.size(), o.elem = 1;
    outs.push_back(o);
  }
  P.for_each_field([&](std::string_view name, const auto& v) {
    outs.push_back(out_array("/particles/" + std::string(name), v, particle_unit(name)));
  });
  outs.push_back(out_array("/walls/enabled", walls, "1"));
  for (const auto* cs : {&pc, &wc}) {
    const std::string g = cs == &pc ? "/contacts/pair/" : "/contacts/wall/";
    outs.push_back(out_array(g + "a", cs->a, "1"));
    outs.push_back(out_array(g + "b", cs->b, "1"));
    for (const auto& c : cs->columns) {
      check_name("contact history column", c.name);
      outs.push_back(out_array(g + "history/" + c.name, c.values, c.unit));
    }
  }
  for (const auto& [rname, arrays] : rec)
    for (const auto& a : arrays) outs.push_back(out_array("/recorders/" + rname + "/" + a.name, a.values, a.unit));

  // Dataset checksum: SHA-256 over (path, type tag, count, bytes) in path order.
  std::vector<const Out*> order;
  for (const auto& o : outs) order.push_back(&o);
  std::sort(order.begin(), order.end(), [](const Out* a, const Out* b) { return a->path < b->path; });
  for (size_t i = 1; i < order.size(); ++i)
    if (order[i]->path == order[i - 1]->path)
      throw std::runtime_error("checkpoint: two datasets named " + order[i]->path);
  Sha256 sum;
  for (const Out* o : order) hash_entry(sum, o->path, o->tag, o->count, o->data, o->count * o->elem);
  const std::string checksum = sum.hex();

  auto fail = [&](const std::string& what) -> void {
    fs::remove(tmp, ec);
    throw std::runtime_error("cannot write checkpoint " + tmp + ": " + what);
  };
  // Built in memory, then written (h5::MemoryFile: HDF5 does no file I/O).
  h5::Image img;
  {
    Hid fcpl(H5Pcreate(H5P_FILE_CREATE), H5Pclose);
    H5Pset_userblock(fcpl, kUserBlock);
    h5::MemoryFile file(fcpl);
    Hid lcpl(H5Pcreate(H5P_LINK_CREATE), H5Pclose);
    H5Pset_create_intermediate_group(lcpl, 1);
    for (const char* g : {"/recorders"}) {
      Hid gr(H5Gcreate2(file, g, lcpl, H5P_DEFAULT, H5P_DEFAULT), H5Gclose);
      if (!gr.ok()) fail(std::string("cannot create group ") + g);
    }
    std::vector<std::string> rnames;
    for (const auto& [rname, arrays] : rec) {
      Hid gr(H5Gcreate2(file, ("/recorders/" + rname).c_str(), lcpl, H5P_DEFAULT, H5P_DEFAULT), H5Gclose);
      if (!gr.ok()) fail("cannot create group /recorders/" + rname);
      std::vector<std::string> an;
      for (const auto& a : arrays) an.push_back(a.name);
      write_string_attr(gr, "order", join(an, ","));
      rnames.push_back(rname);
    }
    {
      Hid gr(H5Gopen2(file, "/recorders", H5P_DEFAULT), H5Gclose);
      write_string_attr(gr, "order", join(rnames, ","));
    }
    for (const auto& o : outs) {
      Hid space, ftype;
      hid_t ft = o.file_type, mt = o.mem_type;
      Hid strtype;
      if (o.string) {
        strtype = Hid(H5Tcopy(H5T_C_S1), H5Tclose);
        H5Tset_size(strtype, std::max<size_t>(o.count, 1));
        H5Tset_strpad(strtype, H5T_STR_NULLPAD);
        ft = mt = strtype;
        space = Hid(H5Screate(H5S_SCALAR), H5Sclose);
      } else {
        const hsize_t dims[1] = {hsize_t(o.count)};
        space = Hid(H5Screate_simple(1, dims, dims), H5Sclose);
      }
      Hid ds(H5Dcreate2(file, o.path.c_str(), ft, space, lcpl, H5P_DEFAULT, H5P_DEFAULT), H5Dclose);
      if (!ds.ok()) fail("cannot create dataset " + o.path);
      const std::string pad = o.string && o.count == 0 ? std::string(1, '\0') : std::string();
      const void* data = pad.empty() ? o.data : pad.data();
      if ((o.count > 0 || o.string) && H5Dwrite(ds, mt, H5S_ALL, H5S_ALL, H5P_DEFAULT, data) < 0)
        fail("cannot write dataset " + o.path);
      write_string_attr(ds, "unit", o.unit);
    }
    write_string_attr(file, "format", kCheckpointFormatName);
    write_num_attr<int32_t>(file, "format_version", kCheckpointFormatVersion);
    write_string_attr(file, "program_version", GRANARIA_VERSION);
    write_string_attr(file, "law", sim.law_name());
    write_string_attr(file, "config_sha256", sha256_hex(rc.resolved_toml));
    write_string_attr(file, "created_utc", utc_now());
    write_num_attr<uint64_t>(file, "step", step);
    write_num_attr<uint64_t>(file, "end_step", end_step);
    write_num_attr<double>(file, "time_s", sim.time());
    write_num_attr<double>(file, "dt_s", sim.dt());
    write_num_attr<uint64_t>(file, "particle_count", P.size());
    double m0 = 0;  // real spheres in quasi-2D too, as the engine
    for (const auto& p : sim.scene().particles)
      m0 += 4.0 / 3.0 * M_PI * sim.scene().materials.at(size_t(p.material)).density * p.radius *
            p.radius * p.radius;
    write_num_attr<uint64_t>(file, "initial_particle_count", sim.scene().particles.size());
    write_num_attr<double>(file, "initial_mass_kg", m0);
    write_num_attr<uint64_t>(file, "pair_contact_count", pc.a.size());
    write_num_attr<uint64_t>(file, "wall_contact_count", wc.a.size());
    write_string_attr(file, "checksum_sha256", checksum);
    img = file.image();
  }
  // The file: the header in the user block, then the image (what follows the user block).
  Sha256 body;
  body.update(img.data(), img.size());
  try {
    h5::write_image(tmp, header_text(kUserBlock + img.size(), body.hex()), img);  // and fsync
  } catch (const std::exception& e) {
    throw std::runtime_error(std::string("cannot write checkpoint: ") + e.what());
  }
  test_pause();
  fs::rename(tmp, final_path, ec);
  if (ec) fail("rename: " + ec.message());
  fsync_path(dir, true);

  // Keep the newest `keep`; temporary files are never valid (a killed writer's leftovers).
  const auto all = list_checkpoints(run_dir);
  for (size_t i = size_t(std::max(keep, 1)); i < all.size(); ++i) fs::remove(all[i], ec);
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    const std::string n = e.path().filename().string();
    if (n.size() > 4 && n.compare(n.size() - 4, 4, ".tmp") == 0) fs::remove(e.path(), ec);
  }
  fsync_path(dir, true);
  return final_path.string();
}

void reseal_checkpoint(const std::string& path) { seal(path); }

// ---- reading -------------------------------------------------------------------------------------

Checkpoint read_checkpoint(const std::string& path) {
  auto fail = [&](const std::string& why) -> void { throw InputError(path + ": " + why); };
  verify_header(path);
  hdf5_quiet();
  Hid file(H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose);
  if (!file.ok()) fail("HDF5 cannot open it");
  Checkpoint ck;
  ck.path = path;
  const auto fmt = read_string_attr(file, "format");
  if (!fmt || *fmt != kCheckpointFormatName) fail("not a Granaria checkpoint (root attribute 'format' missing or wrong)");
  const auto ver = read_num_attr<int32_t>(file, "format_version");
  if (!ver) fail("root attribute 'format_version' missing");
  ck.format_version = *ver;
  ck.program_version = read_string_attr(file, "program_version").value_or("?");
  if (*ver != kCheckpointFormatVersion)
    fail("format version " + std::to_string(*ver) + " (written by granaria " + ck.program_version +
         "); this granaria " GRANARIA_VERSION " reads format version " +
         std::to_string(kCheckpointFormatVersion));
  for (auto [name, dst] : {std::pair{"law", &ck.law}, std::pair{"config_sha256", &ck.config_sha256},
                           std::pair{"checksum_sha256", &ck.checksum_sha256},
                           std::pair{"created_utc", &ck.created_utc}}) {
    const auto v = read_string_attr(file, name);
    if (!v) fail(std::string("root attribute '") + name + "' missing");
    *dst = *v;
  }

  {
    const auto n0 = read_num_attr<uint64_t>(file, "initial_particle_count");
    const auto m0 = read_num_attr<double>(file, "initial_mass_kg");
    if (!n0 || !m0) fail("root attribute 'initial_particle_count' or 'initial_mass_kg' missing");
    ck.initial_particle_count = *n0, ck.initial_mass_kg = *m0;
    // Since session 31; earlier files leave it 0 (resume then ends at run.steps).
    if (const auto e = read_num_attr<uint64_t>(file, "end_step")) ck.end_step = *e;
  }

  std::map<std::string, Blob> data;
  VisitState vs{&data, fs::file_size(path), {}};
  if (H5Lvisit(file, H5_INDEX_NAME, H5_ITER_INC, visit_link, &vs) < 0)
    fail(vs.error.empty() ? "cannot walk the file's groups" : vs.error);

  // Structure: presence, type and length of every dataset.
  auto take = [&](const std::string& p, const std::string& tag) -> Blob& {
    const auto it = data.find(p);
    if (it == data.end()) fail("missing dataset " + p);
    if (it->second.tag != tag)
      fail("dataset " + p + " has type " + it->second.tag + ", expected " + tag);
    it->second.used = true;
    return it->second;
  };
  auto len = [&](const std::string& p, const Blob& b, uint64_t n, const std::string& why) {
    if (b.count != n)
      fail("dataset " + p + " has " + std::to_string(b.count) + " elements, expected " +
           std::to_string(n) + " (" + why + ")");
  };
  auto get = [](const Blob& b, auto& vec) {
    vec.resize(size_t(b.count));
    if (b.count) std::memcpy(vec.data(), b.bytes.data(), b.bytes.size());
  };
  {
    std::vector<uint64_t> s;
    std::vector<double> t, d;
    const Blob& bs = take("/clock/step", "u64");
    len("/clock/step", bs, 1, "a scalar");
    get(bs, s);
    const Blob& bt = take("/clock/time", "f64");
    len("/clock/time", bt, 1, "a scalar");
    get(bt, t);
    const Blob& bd = take("/clock/dt", "f64");
    len("/clock/dt", bd, 1, "a scalar");
    get(bd, d);
    ck.step = s[0], ck.time = t[0], ck.dt = d[0];
  }
  {
    const Blob& b = take("/config/text", "str");
    ck.config_text.assign(b.bytes.begin(), b.bytes.end());
  }
  {
    const Blob& id = take("/particles/id", "u32");
    const uint64_t n = id.count;
    ck.particles.for_each_field([&](std::string_view name, auto& v) {
      using T = typename std::decay_t<decltype(v)>::value_type;
      const std::string p = "/particles/" + std::string(name);
      const Blob& b = take(p, Ty<T>::tag);
      len(p, b, n, "the particle count of /particles/id");
      get(b, v);
    });
  }
  get(take("/walls/enabled", "u8"), ck.wall_enabled);
  for (auto* cs : {&ck.pairs, &ck.walls}) {
    const std::string g = cs == &ck.pairs ? "/contacts/pair/" : "/contacts/wall/";
    const Blob& a = take(g + "a", "u32");
    const Blob& b = take(g + "b", "u32");
    len(g + "b", b, a.count, "the contact count of " + g + "a");
    get(a, cs->a), get(b, cs->b);
    const std::string h = g + "history/";
    for (auto& [p, blob] : data) {
      if (p.rfind(h, 0) != 0) continue;
      const std::string name = p.substr(h.size());
      const Blob& c = take(p, "f64");
      len(p, c, a.count, "the contact count of " + g + "a");
      ContactState::Column col{name, c.unit, {}};
      get(c, col.values);
      cs->columns.push_back(std::move(col));
    }
  }
  {
    Hid rg(H5Gopen2(file, "/recorders", H5P_DEFAULT), H5Gclose);
    if (!rg.ok()) fail("missing group /recorders");
    const auto order = read_string_attr(rg, "order");
    if (!order) fail("group /recorders lacks its 'order' attribute");
    for (const auto& rname : split(*order, ',')) {
      Hid g(H5Gopen2(rg, rname.c_str(), H5P_DEFAULT), H5Gclose);
      if (!g.ok()) fail("missing group /recorders/" + rname);
      const auto ao = read_string_attr(g, "order");
      if (!ao) fail("group /recorders/" + rname + " lacks its 'order' attribute");
      std::vector<NamedArray> arrays;
      for (const auto& an : split(*ao, ',')) {
        const std::string p = "/recorders/" + rname + "/" + an;
        const Blob& b = take(p, "f64");
        NamedArray na{an, b.unit, {}};
        get(b, na.values);
        arrays.push_back(std::move(na));
      }
      ck.recorders.emplace_back(rname, std::move(arrays));
    }
  }
  for (const auto& [p, b] : data)
    if (!b.used) fail("unexpected dataset " + p + " (not part of format version " +
                      std::to_string(kCheckpointFormatVersion) + ")");

  // Dataset checksum, then the config text against its hash.
  Sha256 sum;
  for (const auto& [p, b] : data) hash_entry(sum, p, b.tag, b.count, b.bytes.data(), b.bytes.size());
  const std::string got = sum.hex();
  if (got != ck.checksum_sha256)
    fail("dataset checksum mismatch: computed " + got.substr(0, 16) + "..., recorded " +
         ck.checksum_sha256.substr(0, 16) + "... (corrupt data)");
  if (sha256_hex(ck.config_text) != ck.config_sha256)
    fail("config hash mismatch inside the file: /config/text does not hash to config_sha256");
  return ck;
}

// ---- fitting a checkpoint to a run ---------------------------------------------------------------

std::vector<std::string> physics_config_differences(const std::string& a, const std::string& b,
                                                    std::vector<std::string>* all) {
  const auto fa = flat_config(a, "checkpoint config"), fb = flat_config(b, "run config");
  std::set<std::string> keys;
  for (const auto& [k, v] : fa) keys.insert(k);
  for (const auto& [k, v] : fb) keys.insert(k);
  std::vector<std::string> out;
  for (const auto& k : keys) {
    const auto ia = fa.find(k), ib = fb.find(k);
    const bool same = ia != fa.end() && ib != fb.end() && ia->second == ib->second;
    if (same) continue;
    if (all) all->push_back(k);
    if (!physics_neutral(k)) out.push_back(k);
  }
  return out;
}

std::vector<std::string> check_checkpoint_fits(const Checkpoint& ck, const RunConfig& rc,
                                               const Simulation& sim) {
  auto fail = [&](const std::string& why) -> void { throw InputError(ck.path + ": " + why); };
  if (ck.law != sim.law_name())
    fail("law mismatch: written with contact law '" + ck.law + "', the config gives '" +
         sim.law_name() + "'");
  std::vector<std::string> neutral;
  if (sha256_hex(rc.resolved_toml) != ck.config_sha256) {
    std::vector<std::string> all;
    const auto phys = physics_config_differences(ck.config_text, rc.resolved_toml, &all);
    if (!phys.empty())
      fail("config hash mismatch: the run's config.toml differs from the checkpoint's config in "
           "keys that change the physics: " + join(phys, ", ") +
           " (only run.steps, run.threads, run.min_particles_per_thread, run.progress_interval_s, "
           "run.output_dir, run.name, contact.neighbour_skin_fraction and checkpoint.* may change "
           "between a run and its resume)");
    neutral = all;
  }
  if (std::memcmp(&ck.dt, &rc.scene.dt, sizeof(double)) != 0)
    fail("time step " + std::to_string(ck.dt) + " s differs from the config's " +
         std::to_string(rc.scene.dt) + " s");
  const size_t n_ids = rc.scene.particles.size(), nw = rc.scene.walls.size(),
               nm = rc.scene.materials.size();
  if (ck.wall_enabled.size() != nw)
    fail("holds " + std::to_string(ck.wall_enabled.size()) + " walls, the scene has " + std::to_string(nw));
  const auto& P = ck.particles;
  if (P.size() > n_ids)
    fail("holds " + std::to_string(P.size()) + " particles, the scene has only " + std::to_string(n_ids));
  std::vector<char> seen(n_ids, 0);
  for (size_t k = 0; k < P.size(); ++k) {
    if (P.id[k] >= n_ids || seen[P.id[k]]++)
      fail("particle id " + std::to_string(P.id[k]) + " is out of range or repeated");
    if (P.material[k] < 0 || size_t(P.material[k]) >= nm)
      fail("particle id " + std::to_string(P.id[k]) + " has material index " +
           std::to_string(P.material[k]) + " outside the scene's " + std::to_string(nm));
  }
  for (size_t k = 0; k < ck.pairs.a.size(); ++k)
    if (!(ck.pairs.a[k] < ck.pairs.b[k] && ck.pairs.b[k] < n_ids))
      fail("pair contact " + std::to_string(k) + " has an invalid key (" +
           std::to_string(ck.pairs.a[k]) + ", " + std::to_string(ck.pairs.b[k]) + ")");
  for (size_t k = 0; k < ck.walls.a.size(); ++k)
    if (!(ck.walls.a[k] < n_ids && ck.walls.b[k] < nw))
      fail("wall contact " + std::to_string(k) + " has an invalid key (" +
           std::to_string(ck.walls.a[k]) + ", " + std::to_string(ck.walls.b[k]) + ")");
  return neutral;
}

namespace {
// The checkpoint's columns in the order the law visits them; a missing or extra column is an error.
ContactState in_law_order(const Checkpoint& ck, const ContactState& have, const ContactState& want,
                          const std::string& kind) {
  ContactState s;
  s.a = have.a, s.b = have.b;
  std::vector<std::string> names;
  for (const auto& w : want.columns) names.push_back(w.name);
  for (const auto& w : want.columns) {
    const auto it = std::find_if(have.columns.begin(), have.columns.end(),
                                 [&](const auto& c) { return c.name == w.name; });
    if (it == have.columns.end())
      throw InputError(ck.path + ": missing dataset /contacts/" + kind + "/history/" + w.name +
                       " (law '" + ck.law + "' keeps: " + join(names, ", ") + ")");
    s.columns.push_back(*it);
  }
  if (have.columns.size() != want.columns.size())
    throw InputError(ck.path + ": /contacts/" + kind + "/history holds " +
                     std::to_string(have.columns.size()) + " columns; law '" + ck.law +
                     "' keeps " + std::to_string(want.columns.size()) + ": " + join(names, ", "));
  return s;
}
}  // namespace

void restore_checkpoint(const Checkpoint& ck, Simulation& sim,
                        std::vector<std::unique_ptr<Recorder>>& recorders) {
  const ContactState pairs = in_law_order(ck, ck.pairs, sim.export_contacts(false), "pair");
  const ContactState walls = in_law_order(ck, ck.walls, sim.export_contacts(true), "wall");
  std::vector<std::string> names;
  for (const auto& r : recorders) names.push_back(r->name());
  for (const auto& [rname, arrays] : ck.recorders)
    if (std::find(names.begin(), names.end(), rname) == names.end())
      throw InputError(ck.path + ": holds the state of recorder '" + rname +
                       "', which this config does not create");
  for (auto& r : recorders) {
    const auto it = std::find_if(ck.recorders.begin(), ck.recorders.end(),
                                 [&](const auto& e) { return e.first == r->name(); });
    if (it == ck.recorders.end())
      throw InputError(ck.path + ": lacks the state of recorder '" + r->name() + "'");
  }
  sim.particles_mut() = ck.particles;  // store order kept: the next cell sort starts from it
  for (size_t w = 0; w < ck.wall_enabled.size(); ++w) sim.set_wall_enabled(w, ck.wall_enabled[w] != 0);
  sim.import_contacts(false, pairs);
  sim.import_contacts(true, walls);
  sim.set_clock(ck.step, ck.time);
  for (auto& r : recorders) {
    const auto it = std::find_if(ck.recorders.begin(), ck.recorders.end(),
                                 [&](const auto& e) { return e.first == r->name(); });
    r->restore(it->second);
  }
}

// ---- info ------------------------------------------------------------------------------------------

std::string checkpoint_info(const std::string& path, bool* verifies) {
  std::ostringstream o;
  o << "file: " << path << "\n";
  try {
    const Checkpoint ck = read_checkpoint(path);
    if (verifies) *verifies = true;
    o.precision(10);
    o << "checksum: verifies (file SHA-256 and dataset SHA-256 " << ck.checksum_sha256 << ")\n"
      << "format_version: " << ck.format_version << "\n"
      << "program_version: " << ck.program_version << "\n"
      << "created_utc: " << ck.created_utc << "\n"
      << "law: " << ck.law << "\n"
      << "step: " << ck.step << "\n"
      << "end_step: " << (ck.end_step ? std::to_string(ck.end_step) : std::string("not recorded")) << "\n"
      << "time_s: " << ck.time << "\n"
      << "dt_s: " << ck.dt << "\n"
      << "particles: " << ck.particles.size() << "\n"
      << "pair_contacts: " << ck.pairs.a.size() << " (history:";
    for (const auto& c : ck.pairs.columns) o << " " << c.name;
    o << ")\nwall_contacts: " << ck.walls.a.size() << "\n"
      << "walls_enabled:";
    for (auto w : ck.wall_enabled) o << " " << int(w);
    o << "\nconfig_sha256: " << ck.config_sha256 << "\n";
    double m = 0;
    for (double v : ck.particles.mass) m += v;
    o << "discharged_fraction: "
      << (ck.initial_mass_kg > 0 ? 1.0 - m / ck.initial_mass_kg : 0.0) << " by mass ("
      << ck.initial_particle_count - std::min<uint64_t>(ck.initial_particle_count, ck.particles.size())
      << " of " << ck.initial_particle_count << " particles removed)\n";
    for (const auto& [rname, arrays] : ck.recorders) {
      o << "recorder " << rname << ":";
      for (const auto& a : arrays) o << " " << a.name << "[" << a.values.size() << "]";
      o << "\n";
    }
  } catch (const std::exception& e) {
    if (verifies) *verifies = false;
    o << "checksum: DOES NOT VERIFY: " << e.what() << "\n";
  }
  return o.str();
}

// ---- resume ------------------------------------------------------------------------------------------

RunOutcome resume_run(const std::string& run_dir, const ResumeOptions& opt) {
  const fs::path dir(run_dir);
  if (!fs::is_directory(dir)) throw InputError(run_dir + ": no such run folder");
  if (!fs::exists(dir / "config.toml"))
    throw InputError(run_dir + ": not a run folder (no config.toml)");
  const RunConfig rc = load_config(dir / "config.toml");
  const auto files = list_checkpoints(run_dir);
  if (files.empty())
    throw InputError(run_dir + ": no checkpoint to resume from in " + checkpoint_dir(run_dir));
  auto log = make_logger((dir / "run.log").string(), opt.console);
  std::optional<Checkpoint> ck;
  std::vector<std::string> bad, bad_files;
  for (const auto& f : files) {
    try {
      ck = read_checkpoint(f);
      break;
    } catch (const InputError& e) {
      bad.push_back(e.what());
      bad_files.push_back(f);
      log->warn("checkpoint rejected: {}", e.what());
    }
  }
  if (!ck)
    throw InputError("no checkpoint in " + checkpoint_dir(run_dir) +
                     " verifies (nothing was deleted):\n  " + join(bad, "\n  "));

  const int threads = opt.threads >= 0 ? opt.threads : rc.threads;
  if (threads > 0) omp_set_num_threads(threads);
  auto sim = make_simulation(rc.scene);
  const auto neutral = check_checkpoint_fits(*ck, rc, *sim);
  auto recorders = make_recorders(rc, run_dir);
  restore_checkpoint(*ck, *sim, recorders);
  // By default a run stopped before its end (a signal, a crash) goes on to the end it was
  // started for (its --steps, else run.steps); one that reached it, to run.steps.
  const uint64_t total = opt.steps >= 0 ? uint64_t(opt.steps) : (ck->end_step > ck->step ? ck->end_step : rc.steps);
  if (total < ck->step)
    throw InputError(ck->path + ": the checkpoint is at step " + std::to_string(ck->step) +
                     ", past the requested end step " + std::to_string(total));

  log->info("granaria {} resume of '{}' from {} (step {}, t = {:.9g} s)", GRANARIA_VERSION, rc.name,
            ck->path, ck->step, ck->time);
  // Newer files that failed verification are moved aside (never deleted), so they cannot be
  // mistaken for the newest checkpoint again or crowd out good ones when old ones are pruned.
  for (const auto& f : bad_files) {
    std::error_code ec;
    fs::rename(f, f + ".bad", ec);
    if (!ec) log->warn("moved the rejected checkpoint aside: {}.bad", f);
  }
  if (!neutral.empty())
    log->info("config changed since the checkpoint in non-physics keys only: {}", join(neutral, ", "));
  RunOptions ro;
  ro.console = opt.console;
  ro.threads = threads;
  ro.steps = int64_t(total);
  RunContext ctx{rc, ro, run_dir, log, *sim, recorders, total, omp_get_max_threads(), true};
  return drive(ctx);
}

// ---- cadence and signals ---------------------------------------------------------------------------

CheckpointCadence::CheckpointCadence(const RunConfig& rc, std::string run_dir,
                                     std::shared_ptr<spdlog::logger> log,
                                     const std::vector<std::unique_ptr<Recorder>>& recorders,
                                     uint64_t end_step)
    : rc_(rc), dir_(std::move(run_dir)), log_(std::move(log)), recorders_(recorders), end_step_(end_step),
      last_wall_(now_s()) {}

void CheckpointCadence::after_step(const Simulation& sim) {
  const auto& c = rc_.checkpoint;
  const bool by_steps = c.every_steps > 0 && sim.step() % c.every_steps == 0;
  const bool by_time = c.every_wall_seconds > 0 && now_s() - last_wall_ >= c.every_wall_seconds;
  if (by_steps || by_time) write_now(sim);
}

std::string CheckpointCadence::write_now(const Simulation& sim) {
  if (sim.step() == last_step_) return last_path_;
  const double t0 = now_s();
  try {
    last_path_ = write_checkpoint(dir_, sim, rc_, recorders_, rc_.checkpoint.keep, end_step_);
  } catch (const std::exception& e) {
    // The end's checkpoint retries a failed periodic one of the same step (space may be free).
    log_->error("checkpoint at step {} failed{}: {}", sim.step(), sim.step() == failed_step_ ? " again" : "", e.what());
    failed_step_ = sim.step();
    last_wall_ = now_s();
    return "";
  }
  const double t1 = now_s();
  write_s_ += t1 - t0;
  ++writes_;
  last_wall_ = t1;
  last_step_ = sim.step();
  log_->info("checkpoint {} ({:.1f} ms)", last_path_, 1e3 * (t1 - t0));
  return last_path_;
}

StopSignals::StopSignals() {
  g_stop = 0;
  struct sigaction sa {};
  sa.sa_handler = on_stop_signal;
  sigemptyset(&sa.sa_mask);
  sa.sa_flags = SA_RESTART | SA_RESETHAND;  // a second signal: the default action
  sigaction(SIGINT, &sa, &old_int_);
  sigaction(SIGTERM, &sa, &old_term_);
}
StopSignals::~StopSignals() {
  sigaction(SIGINT, &old_int_, nullptr);
  sigaction(SIGTERM, &old_term_, nullptr);
}
bool StopSignals::requested() { return g_stop != 0; }
int StopSignals::signal_number() { return int(g_stop); }

}  // namespace granaria::io
