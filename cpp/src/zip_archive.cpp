#include "dse/zip_archive.hpp"

#include <zlib.h>

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <stdexcept>

#include "dse/json_file.hpp"

namespace dse {

namespace {

constexpr uint32_t kEndSig = 0x06054b50, kZip64EndSig = 0x06064b50, kZip64LocatorSig = 0x07064b50;
constexpr uint32_t kCentralSig = 0x02014b50, kLocalSig = 0x04034b50;
constexpr size_t kEndSize = 22, kCentralSize = 46, kLocalSize = 30, kLocatorSize = 20;
constexpr size_t kZip64EndSize = 56;
constexpr size_t kMaxComment = 0xFFFF;

class Damaged {
 public:
  explicit Damaged(std::string where) : where_(std::move(where)) {}
  [[noreturn]] void operator()(const std::string& what) const {
    throw std::invalid_argument(where_ + " is damaged: " + what);
  }

 private:
  std::string where_;
};

uint64_t le(const std::string& b, size_t at, int bytes) {
  uint64_t v = 0;
  for (int i = bytes - 1; i >= 0; --i) v = (v << 8) | static_cast<unsigned char>(b[at + i]);
  return v;
}

uint32_t crc_of_stored(const std::string& b, size_t at, uint64_t size) {
  uLong crc = crc32(0L, Z_NULL, 0);
  const auto* p = reinterpret_cast<const Bytef*>(b.data() + at);
  while (size > 0) {
    const uInt n = static_cast<uInt>(std::min<uint64_t>(size, 1u << 30));
    crc = crc32(crc, p, n);
    p += n;
    size -= n;
  }
  return static_cast<uint32_t>(crc);
}

// Inflates a raw deflate stream chunk by chunk; returns false when the data is not a whole
// stream. `out_size` / `crc` are what it inflated to.
bool crc_of_deflated(const std::string& b, size_t at, uint64_t size, uint64_t* out_size,
                     uint32_t* crc) {
  z_stream zs{};
  if (inflateInit2(&zs, -MAX_WBITS) != Z_OK) return false;
  zs.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(b.data() + at));
  zs.avail_in = static_cast<uInt>(std::min<uint64_t>(size, 1u << 30));
  unsigned char chunk[1 << 15];
  uLong c = crc32(0L, Z_NULL, 0);
  uint64_t total = 0;
  int rc = Z_OK;
  while (rc == Z_OK) {
    zs.next_out = chunk;
    zs.avail_out = sizeof chunk;
    rc = inflate(&zs, Z_NO_FLUSH);
    const uInt got = static_cast<uInt>(sizeof chunk - zs.avail_out);
    c = crc32(c, chunk, got);
    total += got;
    if (rc == Z_BUF_ERROR && zs.avail_in == 0) break;  // input ended before the stream did
  }
  inflateEnd(&zs);
  *out_size = total;
  *crc = static_cast<uint32_t>(c);
  return rc == Z_STREAM_END;
}

}  // namespace

std::vector<std::string> check_zip_archive(const std::string& path, const std::string& where) {
  const std::string label = where.empty() ? path : where;
  const std::string b = read_file_bytes(path, label);
  const Damaged damaged(label);
  const size_t n = b.size();
  if (n < kEndSize) damaged("truncated (" + std::to_string(n) + " bytes, no zip end record)");
  // The end record: the last kEndSig whose comment reaches exactly to the end of the file.
  size_t end = std::string::npos;
  const size_t lowest = n > kEndSize + kMaxComment ? n - kEndSize - kMaxComment : 0;
  for (size_t at = n - kEndSize + 1; at-- > lowest;) {
    if (le(b, at, 4) == kEndSig && at + kEndSize + le(b, at + 20, 2) == n) {
      end = at;
      break;
    }
  }
  if (end == std::string::npos) {
    damaged("truncated (a zip archive of " + std::to_string(n) + " bytes without its end record)");
  }
  uint64_t entries = le(b, end + 10, 2), cd_size = le(b, end + 12, 4), cd_at = le(b, end + 16, 4);
  if (entries == 0xFFFF || cd_size == 0xFFFFFFFF || cd_at == 0xFFFFFFFF) {
    if (end < kLocatorSize || le(b, end - kLocatorSize, 4) != kZip64LocatorSig) {
      damaged("the zip64 end-record locator is missing");
    }
    const uint64_t z = le(b, end - kLocatorSize + 8, 8);
    if (z > n - kZip64EndSize || le(b, z, 4) != kZip64EndSig) {
      damaged("the zip64 end record is missing or out of the file");
    }
    entries = le(b, z + 32, 8);
    cd_size = le(b, z + 40, 8);
    cd_at = le(b, z + 48, 8);
  }
  if (cd_at > n || cd_size > n - cd_at) damaged("the central directory lies outside the file");
  std::vector<std::string> names;
  size_t at = cd_at;
  for (uint64_t i = 0; i < entries; ++i) {
    if (at + kCentralSize > cd_at + cd_size || le(b, at, 4) != kCentralSig) {
      damaged("central directory entry " + std::to_string(i) + " of " + std::to_string(entries) +
              " is missing or malformed");
    }
    const uint64_t method = le(b, at + 10, 2), crc = le(b, at + 16, 4);
    uint64_t csize = le(b, at + 20, 4), usize = le(b, at + 24, 4), local = le(b, at + 42, 4);
    const size_t name_len = le(b, at + 28, 2), extra_len = le(b, at + 30, 2);
    const size_t comment_len = le(b, at + 32, 2);
    const size_t next = at + kCentralSize + name_len + extra_len + comment_len;
    if (next > cd_at + cd_size)
      damaged("central directory entry " + std::to_string(i) + " overruns it");
    const std::string name = b.substr(at + kCentralSize, name_len);
    const std::string member = "member \"" + name + "\"";
    // zip64 sizes / offset: the extra field 0x0001 holds, in order, those that are 0xFFFFFFFF.
    for (size_t e = at + kCentralSize + name_len;
         e + 4 <= at + kCentralSize + name_len + extra_len;) {
      const uint64_t id = le(b, e, 2), len = le(b, e + 2, 2);
      size_t v = e + 4;
      if (id == 0x0001) {
        for (uint64_t* field : {&usize, &csize, &local}) {
          if (*field != 0xFFFFFFFF) continue;
          if (v + 8 > e + 4 + len) damaged(member + ": its zip64 extra field is short");
          *field = le(b, v, 8);
          v += 8;
        }
      }
      e += 4 + len;
    }
    if (local > n - kLocalSize || le(b, local, 4) != kLocalSig) {
      damaged(member + ": its local header is missing or out of the file");
    }
    const size_t data = local + kLocalSize + le(b, local + 26, 2) + le(b, local + 28, 2);
    if (data > n || csize > n - data) {
      damaged(member + ": its data runs past the end of the file (truncated)");
    }
    uint64_t got_size = csize;
    uint32_t got_crc = 0;
    if (method == 0) {
      if (csize != usize) damaged(member + ": stored with different sizes");
      got_crc = crc_of_stored(b, data, csize);
    } else if (method == 8) {
      if (!crc_of_deflated(b, data, csize, &got_size, &got_crc)) {
        damaged(member + ": its deflated data is not a whole stream");
      }
    } else {
      damaged(member + ": compression method " + std::to_string(method) +
              " (torch writes stored or deflated members)");
    }
    if (got_size != usize) {
      damaged(member + ": " + std::to_string(got_size) + " bytes, the directory says " +
              std::to_string(usize));
    }
    if (got_crc != crc) damaged(member + ": its data does not match its CRC-32");
    names.push_back(name);
    at = next;
  }
  return names;
}

}  // namespace dse
