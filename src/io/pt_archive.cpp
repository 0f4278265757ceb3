#include "lde/io/pt_archive.hpp"

#include <fmt/format.h>

#include <cstring>
#include <memory>
#include <optional>

#include "lde/core/error.hpp"

namespace lde::io {
namespace {

// ---- zip ---------------------------------------------------------------------------------------

constexpr std::uint32_t kLocalSig = 0x04034b50;
constexpr std::uint32_t kCentralSig = 0x02014b50;
constexpr std::uint32_t kEndSig = 0x06054b50;
constexpr std::uint32_t kZip64LocatorSig = 0x07064b50;
constexpr std::uint32_t kZip64EndSig = 0x06064b50;

/// Little-endian reads with bounds checks; every failure names the record being read.
class Bytes {
 public:
  Bytes(std::string_view b, const std::string& path) : b_(b), path_(path) {}
  std::size_t size() const { return b_.size(); }
  bool fits(std::uint64_t at, std::uint64_t n) const { return at <= b_.size() && n <= b_.size() - at; }
  void need(std::uint64_t at, std::uint64_t n, const std::string& field, const char* what) const {
    if (!fits(at, n))
      throw DataError(path_, field, fmt::format("{} at byte {} runs past the end of the file ({} bytes)", what, at,
                                                b_.size()));
  }
  std::uint64_t le(std::uint64_t at, int n) const {
    std::uint64_t v = 0;
    for (int i = n - 1; i >= 0; --i) v = (v << 8) | static_cast<unsigned char>(b_[at + static_cast<std::size_t>(i)]);
    return v;
  }
  std::string_view view(std::uint64_t at, std::uint64_t n) const { return b_.substr(at, n); }

 private:
  std::string_view b_;
  const std::string& path_;
};

struct Record {
  std::uint64_t size = 0;             // uncompressed
  std::optional<std::string_view> stored;  // the bytes, when stored uncompressed
};

struct Zip {
  std::string prefix;
  std::map<std::string, Record> records;  // without "prefix/"
};

Zip read_zip(const Bytes& z, const std::string& path) {
  const std::string field = "zip";
  if (z.size() < 22) throw DataError(path, field, "too short for a zip archive (a PyTorch archive is one)");
  // End of central directory: the last 22 bytes, or earlier by a comment of at most 65 535 bytes.
  std::optional<std::uint64_t> eocd;
  const std::uint64_t lowest = z.size() > 22 + 65535 ? z.size() - 22 - 65535 : 0;
  for (std::uint64_t at = z.size() - 22;; --at) {
    if (z.le(at, 4) == kEndSig && at + 22 + z.le(at + 20, 2) == z.size()) {
      eocd = at;
      break;
    }
    if (at == lowest) break;
  }
  if (!eocd) throw DataError(path, field, "no zip end-of-central-directory record: not a PyTorch archive, or truncated");
  std::uint64_t entries = z.le(*eocd + 10, 2);
  std::uint64_t cd_size = z.le(*eocd + 12, 4);
  std::uint64_t cd_off = z.le(*eocd + 16, 4);
  if (entries == 0xFFFF || cd_size == 0xFFFFFFFF || cd_off == 0xFFFFFFFF) {
    if (*eocd < 20 || z.le(*eocd - 20, 4) != kZip64LocatorSig)
      throw DataError(path, field, "zip64 sizes without a zip64 end-of-central-directory locator");
    const std::uint64_t at = z.le(*eocd - 20 + 8, 8);
    z.need(at, 56, field, "zip64 end-of-central-directory record");
    if (z.le(at, 4) != kZip64EndSig) throw DataError(path, field, "bad zip64 end-of-central-directory signature");
    entries = z.le(at + 32, 8);
    cd_size = z.le(at + 40, 8);
    cd_off = z.le(at + 48, 8);
  }
  z.need(cd_off, cd_size, field, "central directory");
  if (entries > cd_size / 46)
    throw DataError(path, field, fmt::format("{} entries cannot fit a central directory of {} bytes", entries, cd_size));

  Zip out;
  std::uint64_t at = cd_off;
  const std::uint64_t cd_end = cd_off + cd_size;
  for (std::uint64_t i = 0; i < entries; ++i) {
    if (at + 46 > cd_end || z.le(at, 4) != kCentralSig)
      throw DataError(path, field, fmt::format("central directory entry {} is damaged", i));
    const std::uint64_t method = z.le(at + 10, 2);
    std::uint64_t csize = z.le(at + 20, 4), usize = z.le(at + 24, 4);
    const std::uint64_t nlen = z.le(at + 28, 2), elen = z.le(at + 30, 2), clen = z.le(at + 32, 2);
    std::uint64_t local = z.le(at + 42, 4);
    if (at + 46 + nlen + elen + clen > cd_end)
      throw DataError(path, field, fmt::format("central directory entry {} runs past the directory", i));
    const std::string name(z.view(at + 46, nlen));
    // Zip64 extra field: 64-bit values for exactly the fields that read 0xFFFFFFFF.
    for (std::uint64_t e = at + 46 + nlen, e_end = e + elen; e + 4 <= e_end;) {
      const std::uint64_t id = z.le(e, 2), len = z.le(e + 2, 2);
      if (e + 4 + len > e_end) throw DataError(path, name, "zip extra field runs past its entry");
      if (id == 0x0001) {
        std::uint64_t f = e + 4;
        auto take = [&](std::uint64_t& v) {
          if (v != 0xFFFFFFFF) return;
          if (f + 8 > e + 4 + len) throw DataError(path, name, "zip64 extra field too short");
          v = z.le(f, 8);
          f += 8;
        };
        take(usize);
        take(csize);
        take(local);
      }
      e += 4 + len;
    }
    z.need(local, 30, name, "local file header");
    if (z.le(local, 4) != kLocalSig) throw DataError(path, name, "bad local file header signature");
    const std::uint64_t data = local + 30 + z.le(local + 26, 2) + z.le(local + 28, 2);
    z.need(data, csize, name, "record data");
    if (method != 0 && method != 8) throw DataError(path, name, fmt::format("unsupported zip compression method {}", method));
    if (method == 0 && csize != usize)
      throw DataError(path, name, fmt::format("stored record with {} bytes in the file but size {}", csize, usize));

    const auto slash = name.find('/');
    if (slash == std::string::npos || slash == 0)
      throw DataError(path, name, "record outside the archive's top folder (not a PyTorch archive)");
    const std::string top = name.substr(0, slash);
    if (out.prefix.empty()) out.prefix = top;
    // LibTorch looks records up under the first record's folder; others are unreachable, not harmful.
    if (top == out.prefix) {
      Record r;
      r.size = usize;
      if (method == 0) r.stored = z.view(data, csize);
      if (!out.records.emplace(name.substr(slash + 1), r).second)
        throw DataError(path, name, "record appears twice in the archive");
    }
    at += 46 + nlen + elen + clen;
  }
  if (out.records.empty()) throw DataError(path, field, "empty zip archive (not a PyTorch archive)");
  return out;
}

// ---- pickle ------------------------------------------------------------------------------------

/// Just enough of a value to check what LibTorch's unpickler trusts: integers, strings, globals,
/// tuples (a tensor's size and stride, a storage's persistent id) and storages; everything else
/// is opaque.
struct Value {
  enum class Kind { opaque, integer, string, global, tuple, storage } kind = Kind::opaque;
  std::int64_t i = 0;
  std::string s;
  std::vector<std::shared_ptr<const Value>> items;
  std::int64_t storage = -1;  // index into PtArchiveInfo::storages
};
using V = std::shared_ptr<const Value>;

std::int64_t itemsize_of(std::string_view type) {
  static const std::pair<std::string_view, std::int64_t> kSizes[] = {
      {"FloatStorage", 4},  {"DoubleStorage", 8},  {"HalfStorage", 2},         {"BFloat16Storage", 2},
      {"LongStorage", 8},   {"IntStorage", 4},     {"ShortStorage", 2},        {"CharStorage", 1},
      {"ByteStorage", 1},   {"BoolStorage", 1},    {"ComplexFloatStorage", 8}, {"ComplexDoubleStorage", 16},
      {"QInt8Storage", 1},  {"QUInt8Storage", 1},  {"QInt32Storage", 4},       {"QUInt4x2Storage", 1},
      {"QUInt2x4Storage", 1}};
  for (const auto& [name, size] : kSizes)
    if (type == name) return size;
  return 0;
}

class PickleCheck {
 public:
  PickleCheck(const Zip& zip, std::string record, std::string_view bytes, const std::string& path, PtArchiveInfo& info)
      : zip_(zip), record_(std::move(record)), p_(bytes), path_(path), info_(info) {
    // data.pkl's storages live under data/, constants.pkl's under constants/; other pickles
    // (TorchScript debug info) have none.
    const auto base = record_.substr(0, record_.size() - 4);
    if (base == "data" || base == "constants") storage_dir_ = base + "/";
  }

  void run() {
    while (true) {
      if (pos_ >= p_.size()) fail(pos_, "ends without STOP");
      const std::size_t at = pos_;
      const auto op = static_cast<unsigned char>(p_[pos_++]);
      if (op == '.') return;  // STOP: LibTorch reads no further
      step(op, at);
    }
  }

 private:
  [[noreturn]] void fail(std::size_t at, const std::string& why) const {
    throw DataError(path_, record_, fmt::format("pickle damaged at byte {}: {}", at, why));
  }
  std::string_view take(std::size_t n, std::size_t at, const char* what) {
    if (n > p_.size() - pos_) fail(at, fmt::format("{} of {} bytes runs past the end", what, n));
    const auto v = p_.substr(pos_, n);
    pos_ += n;
    return v;
  }
  std::uint64_t uint(int n, std::size_t at) {
    const auto b = take(static_cast<std::size_t>(n), at, "argument");
    std::uint64_t v = 0;
    for (int i = n - 1; i >= 0; --i) v = (v << 8) | static_cast<unsigned char>(b[static_cast<std::size_t>(i)]);
    return v;
  }
  std::string_view line(std::size_t at) {
    const auto nl = p_.find('\n', pos_);
    if (nl == std::string_view::npos) fail(at, "GLOBAL name without its newline");
    const auto v = p_.substr(pos_, nl - pos_);
    pos_ = nl + 1;
    return v;
  }
  void push(V v) { stack_.push_back(std::move(v)); }
  V pop(std::size_t at) {
    if (stack_.size() <= floor()) fail(at, "stack underflow");
    V v = std::move(stack_.back());
    stack_.pop_back();
    return v;
  }
  const V& top(std::size_t at) const {
    if (stack_.size() <= floor()) fail(at, "stack underflow");
    return stack_.back();
  }
  std::size_t floor() const { return marks_.empty() ? 0 : marks_.back(); }
  std::vector<V> pop_mark(std::size_t at) {
    if (marks_.empty()) fail(at, "no MARK to pop to");
    const std::size_t m = marks_.back();
    marks_.pop_back();
    std::vector<V> items(std::make_move_iterator(stack_.begin() + static_cast<std::ptrdiff_t>(m)),
                         std::make_move_iterator(stack_.end()));
    stack_.resize(m);
    return items;
  }
  static V make(Value::Kind k) {
    auto v = std::make_shared<Value>();
    v->kind = k;
    return v;
  }
  static V opaque() {
    static const V kOpaque = make(Value::Kind::opaque);
    return kOpaque;
  }
  static V integer(std::int64_t i) {
    auto v = std::make_shared<Value>();
    v->kind = Value::Kind::integer;
    v->i = i;
    return v;
  }
  static V string(Value::Kind k, std::string_view s) {
    auto v = std::make_shared<Value>();
    v->kind = k;
    v->s = std::string(s);
    return v;
  }
  static V tuple(std::vector<V> items) {
    auto v = std::make_shared<Value>();
    v->kind = Value::Kind::tuple;
    v->items = std::move(items);
    return v;
  }
  void put(std::uint64_t id, std::size_t at) {
    // LibTorch sizes its memo table by the index it reads: bound it by what this pickle can hold.
    if (id > p_.size()) fail(at, fmt::format("memo index {} beyond anything a {}-byte pickle can store", id, p_.size()));
    if (memo_.size() <= id) memo_.resize(id + 1);
    memo_[id] = top(at);
  }
  void get(std::uint64_t id, std::size_t at) {
    if (id >= memo_.size() || !memo_[id]) fail(at, fmt::format("memo index {} read before it was stored", id));
    push(memo_[id]);
  }

  void persistent_id(const V& pid, std::size_t at) {
    // ('storage', torch.<Type>Storage, key, location, numel)
    const auto& it = pid->items;
    if (pid->kind != Value::Kind::tuple || it.size() < 5 || it[0]->kind != Value::Kind::string ||
        it[0]->s != "storage")
      fail(at, "persistent id is not a tensor storage");
    if (storage_dir_.empty()) fail(at, "a tensor storage in a pickle that has none");
    if (it[1]->kind != Value::Kind::global) fail(at, "storage type is not a global name");
    const std::string type = it[1]->s.rfind("torch ", 0) == 0 ? it[1]->s.substr(6) : it[1]->s;
    const std::int64_t itemsize = itemsize_of(type);
    if (itemsize == 0) fail(at, fmt::format("unknown storage type '{}'", it[1]->s));
    if (it[2]->kind != Value::Kind::string) fail(at, "storage key is not a string");
    if (it[4]->kind != Value::Kind::integer || it[4]->i < 0) fail(at, "storage element count is not a count");
    const std::string rec = storage_dir_ + it[2]->s;
    const auto r = zip_.records.find(rec);
    if (r == zip_.records.end()) throw DataError(path_, rec, "the record of a tensor storage is missing");
    const std::int64_t numel = it[4]->i;
    if (numel > static_cast<std::int64_t>(r->second.size / static_cast<std::uint64_t>(itemsize)) ||
        static_cast<std::uint64_t>(numel * itemsize) != r->second.size)
      throw DataError(path_, rec,
                      fmt::format("record holds {} bytes, but {} declares {} {} elements ({} bytes each)",
                                  r->second.size, record_, numel, type, itemsize));
    auto v = std::make_shared<Value>();
    v->kind = Value::Kind::storage;
    v->storage = static_cast<std::int64_t>(info_.storages.size());
    info_.storages.push_back({rec, type, numel, itemsize});
    push(v);
  }

  /// torch._utils._rebuild_tensor_v2(storage, storage_offset, size, stride, ...): LibTorch views
  /// the storage with these; every element must lie inside it.
  void rebuild_tensor(const V& args, std::size_t at) {
    const auto& a = args->items;
    if (args->kind != Value::Kind::tuple || a.size() < 4 || a[0]->kind != Value::Kind::storage ||
        a[1]->kind != Value::Kind::integer || a[2]->kind != Value::Kind::tuple || a[3]->kind != Value::Kind::tuple ||
        a[2]->items.size() != a[3]->items.size())
      fail(at, "tensor arguments are not (storage, offset, size, stride)");
    const auto& st = info_.storages[static_cast<std::size_t>(a[0]->storage)];
    if (a[1]->i < 0) fail(at, "negative storage offset");
    // The last element's index, offset + Σ (size_d − 1) · stride_d, without overflow.
    std::int64_t last = a[1]->i;
    bool empty = false;
    for (std::size_t d = 0; d < a[2]->items.size(); ++d) {
      const auto& n = a[2]->items[d];
      const auto& s = a[3]->items[d];
      if (n->kind != Value::Kind::integer || s->kind != Value::Kind::integer || n->i < 0 || s->i < 0)
        fail(at, "tensor size or stride is not a non-negative integer");
      if (n->i == 0) empty = true;
      std::int64_t term = 0;
      if (__builtin_mul_overflow(n->i > 0 ? n->i - 1 : 0, s->i, &term) || __builtin_add_overflow(last, term, &last))
        fail(at, "tensor size and stride overflow");
    }
    if (!empty && last >= st.numel)
      throw DataError(path_, st.record,
                      fmt::format("a tensor of {} reaches element {} of a storage of {}", record_,
                                  last, st.numel));
    ++info_.tensors;
    push(opaque());
  }

  void step(unsigned char op, std::size_t at) {
    switch (op) {
      case 0x80: take(1, at, "PROTO"); break;                       // PROTO
      case 0x95: take(8, at, "FRAME"); break;                       // FRAME
      case '(': marks_.push_back(stack_.size()); break;             // MARK
      case '0': pop(at); break;                                     // POP
      case '1': pop_mark(at); break;                                // POP_MARK
      case '2': push(top(at)); break;                               // DUP
      case 'N': case 0x88: case 0x89: push(opaque()); break;        // NONE NEWTRUE NEWFALSE
      case ')': push(tuple({})); break;                             // EMPTY_TUPLE
      case ']': case '}': case 0x8f: push(opaque()); break;         // EMPTY_LIST EMPTY_DICT EMPTY_SET
      case 't': push(tuple(pop_mark(at))); break;                   // TUPLE
      case 0x85: case 0x86: case 0x87: {                            // TUPLE1..3
        std::vector<V> items(static_cast<std::size_t>(op - 0x84));
        for (auto i = items.size(); i-- > 0;) items[i] = pop(at);
        push(tuple(std::move(items)));
        break;
      }
      case 'l': case 'd': case 0x91: pop_mark(at); push(opaque()); break;  // LIST DICT FROZENSET
      case 'a': pop(at); top(at); break;                            // APPEND
      case 's': pop(at); pop(at); top(at); break;                   // SETITEM
      case 'e': case 'u': case 0x90: pop_mark(at); top(at); break;  // APPENDS SETITEMS ADDITEMS
      case 'J': push(integer(static_cast<std::int32_t>(uint(4, at)))); break;  // BININT
      case 'K': push(integer(static_cast<std::int64_t>(uint(1, at)))); break;  // BININT1
      case 'M': push(integer(static_cast<std::int64_t>(uint(2, at)))); break;  // BININT2
      case 0x8a: case 0x8b: {                                       // LONG1 LONG4
        const std::uint64_t n = uint(op == 0x8a ? 1 : 4, at);
        const auto b = take(n, at, "LONG");
        if (n > 8) {
          push(opaque());
          break;
        }
        std::uint64_t v = 0;
        for (std::size_t i = n; i-- > 0;) v = (v << 8) | static_cast<unsigned char>(b[i]);
        if (n > 0 && n < 8 && (v >> (8 * n - 1)) & 1) v |= ~std::uint64_t{0} << (8 * n);  // sign-extend
        push(integer(static_cast<std::int64_t>(v)));
        break;
      }
      case 'G': take(8, at, "BINFLOAT"); push(opaque()); break;     // BINFLOAT
      case 'X': case 'T': case 'B':                                 // BINUNICODE BINSTRING BINBYTES
        push(string(Value::Kind::string, take(uint(4, at), at, "string")));
        break;
      case 0x8c: case 'U': case 'C':                                // SHORT_BINUNICODE/BINSTRING/BINBYTES
        push(string(Value::Kind::string, take(uint(1, at), at, "string")));
        break;
      case 0x8d: case 0x8e:                                         // BINUNICODE8 BINBYTES8
        push(string(Value::Kind::string, take(uint(8, at), at, "string")));
        break;
      case 'c': {                                                   // GLOBAL
        const auto module = line(at);
        const auto name = line(at);
        push(string(Value::Kind::global, std::string(module) + " " + std::string(name)));
        break;
      }
      case 0x93: {                                                  // STACK_GLOBAL
        const V name = pop(at), module = pop(at);
        if (name->kind != Value::Kind::string || module->kind != Value::Kind::string)
          fail(at, "STACK_GLOBAL of something other than two strings");
        push(string(Value::Kind::global, module->s + " " + name->s));
        break;
      }
      case 'R': {                                                   // REDUCE
        const V args = pop(at), fn = pop(at);
        if (fn->kind == Value::Kind::global &&
            (fn->s == "torch._utils _rebuild_tensor_v2" || fn->s == "torch._utils _rebuild_tensor"))
          rebuild_tensor(args, at);
        else
          push(opaque());
        break;
      }
      case 'b': pop(at); top(at); break;                            // BUILD
      case 0x81: pop(at); pop(at); push(opaque()); break;           // NEWOBJ
      case 0x92: pop(at); pop(at); pop(at); push(opaque()); break;  // NEWOBJ_EX
      case 'Q': persistent_id(pop(at), at); break;                  // BINPERSID
      case 'q': put(uint(1, at), at); break;                        // BINPUT
      case 'r': put(uint(4, at), at); break;                        // LONG_BINPUT
      case 0x94: put(memo_.size(), at); break;                      // MEMOIZE
      case 'h': get(uint(1, at), at); break;                        // BINGET
      case 'j': get(uint(4, at), at); break;                        // LONG_BINGET
      default:
        // The text opcodes of protocol 0, extension codes and PERSID: LibTorch never writes them.
        fail(at, fmt::format("opcode 0x{:02x} is not one a PyTorch archive uses", op));
    }
  }

  const Zip& zip_;
  const std::string record_;
  const std::string_view p_;
  const std::string& path_;
  PtArchiveInfo& info_;
  std::string storage_dir_;
  std::size_t pos_ = 0;
  std::vector<V> stack_;
  std::vector<std::size_t> marks_;
  std::vector<V> memo_;
};

}  // namespace

PtArchiveInfo check_pt_archive(std::string_view bytes, const std::string& path) {
  const Bytes z(bytes, path);
  const Zip zip = read_zip(z, path);
  PtArchiveInfo info;
  info.prefix = zip.prefix;
  for (const auto& [name, r] : zip.records) info.record_sizes.emplace(name, r.size);
  for (const auto& [name, r] : zip.records) {
    if (name.size() < 4 || name.compare(name.size() - 4, 4, ".pkl") != 0) continue;
    if (!r.stored) throw DataError(path, name, "compressed pickle (LibTorch stores them uncompressed)");
    PickleCheck(zip, name, *r.stored, path, info).run();
  }
  if (!zip.records.count("data.pkl")) throw DataError(path, "data.pkl", "missing: not a PyTorch archive");
  return info;
}

}  // namespace lde::io
