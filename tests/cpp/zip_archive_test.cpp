// The zip check before libtorch reads an encoder: whole archives pass with their member names,
// a flipped bit, a truncation or a broken directory is refused naming the file and the member.
#include "dse/zip_archive.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <zlib.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <stdexcept>
#include <string>
#include <vector>

namespace dse {
namespace {

using ::testing::AllOf;
using ::testing::ElementsAre;
using ::testing::HasSubstr;
using ::testing::ThrowsMessage;

struct Member {
  std::string name, data;
  bool deflate;
};

void put(std::string& b, uint64_t v, int bytes) {
  for (int i = 0; i < bytes; ++i) b.push_back(static_cast<char>((v >> (8 * i)) & 0xFF));
}

std::string raw_deflate(const std::string& data) {
  z_stream zs{};
  deflateInit2(&zs, Z_BEST_COMPRESSION, Z_DEFLATED, -MAX_WBITS, 8, Z_DEFAULT_STRATEGY);
  std::string out(deflateBound(&zs, data.size()), '\0');
  zs.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(data.data()));
  zs.avail_in = static_cast<uInt>(data.size());
  zs.next_out = reinterpret_cast<Bytef*>(out.data());
  zs.avail_out = static_cast<uInt>(out.size());
  deflate(&zs, Z_FINISH);
  out.resize(zs.total_out);
  deflateEnd(&zs);
  return out;
}

// A zip archive as zip writers lay it out: local headers and data, central directory, end.
std::string make_zip(const std::vector<Member>& members) {
  std::string b, cd;
  for (const Member& m : members) {
    const std::string payload = m.deflate ? raw_deflate(m.data) : m.data;
    const uint32_t crc = static_cast<uint32_t>(
        crc32(0L, reinterpret_cast<const Bytef*>(m.data.data()), static_cast<uInt>(m.data.size())));
    const size_t offset = b.size();
    put(b, 0x04034b50, 4);
    put(b, 20, 2), put(b, 0, 2), put(b, m.deflate ? 8 : 0, 2), put(b, 0, 4);
    put(b, crc, 4), put(b, payload.size(), 4), put(b, m.data.size(), 4);
    put(b, m.name.size(), 2), put(b, 0, 2);
    b += m.name + payload;
    put(cd, 0x02014b50, 4);
    put(cd, 20, 2), put(cd, 20, 2), put(cd, 0, 2), put(cd, m.deflate ? 8 : 0, 2), put(cd, 0, 4);
    put(cd, crc, 4), put(cd, payload.size(), 4), put(cd, m.data.size(), 4);
    put(cd, m.name.size(), 2), put(cd, 0, 2), put(cd, 0, 2), put(cd, 0, 2), put(cd, 0, 2);
    put(cd, 0, 4), put(cd, offset, 4);
    cd += m.name;
  }
  const size_t cd_at = b.size();
  b += cd;
  put(b, 0x06054b50, 4);
  put(b, 0, 2), put(b, 0, 2), put(b, members.size(), 2), put(b, members.size(), 2);
  put(b, cd.size(), 4), put(b, cd_at, 4), put(b, 0, 2);
  return b;
}

std::string write(const std::string& name, const std::string& bytes) {
  const auto path = std::filesystem::temp_directory_path() / ("dse_zip_test_" + name + ".zip");
  std::ofstream(path, std::ios::binary) << bytes;
  return path.string();
}

const std::vector<Member> kMembers = {
    {"model/data/0", std::string(4096, '\x11') + "weights", false},
    {"model/code/net.py", std::string(2000, 'a') + "def forward(self): return x", true},
};

TEST(CheckZipArchive, AWholeArchiveGivesItsMemberNames) {
  EXPECT_THAT(check_zip_archive(write("good", make_zip(kMembers))),
              ElementsAre("model/data/0", "model/code/net.py"));
}

TEST(CheckZipArchive, DamageIsRefusedNamingTheFileAndTheMember) {
  const std::string good = make_zip(kMembers);
  std::string stored = good, deflated = good, directory = good;
  stored[30 + 12 + 2000] ^= 0x04;                             // inside the stored member's data
  deflated[good.find("model/code/net.py") + 17 + 5] ^= 0x40;  // inside the deflated stream
  directory[good.size() - 3] = '\x7f';  // the central directory's offset, far out of the file
  const std::vector<std::pair<std::string, std::vector<std::string>>> cases = {
      {"stored", {"member \"model/data/0\"", "does not match its CRC-32"}},
      {"deflated", {"member \"model/code/net.py\""}},
      {"truncated", {"truncated"}},
      {"directory", {"central directory lies outside the file"}},
  };
  const std::map<std::string, std::string> bytes = {{"stored", stored},
                                                    {"deflated", deflated},
                                                    {"truncated", good.substr(0, good.size() - 9)},
                                                    {"directory", directory}};
  for (const auto& [name, words] : cases) {
    const std::string path = write(name, bytes.at(name));
    auto matcher = HasSubstr(path + " is damaged");
    EXPECT_THAT([&] { check_zip_archive(path); },
                ThrowsMessage<std::invalid_argument>(
                    AllOf(matcher, HasSubstr(words.front()), HasSubstr(words.back()))))
        << name;
  }
}

TEST(CheckZipArchive, AnEmptyOrMissingFileIsRefusedByName) {
  EXPECT_THAT([] { check_zip_archive(write("empty", ""), "reward model X"); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("reward model X")));
  EXPECT_THAT([] { check_zip_archive("/nonexistent/m.pt"); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("/nonexistent/m.pt")));
}

}  // namespace
}  // namespace dse
