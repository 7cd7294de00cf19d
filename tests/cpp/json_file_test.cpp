// The shared JSON file reader: every refusal names the file (or caller) and the problem.
#include "dse/json_file.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <string>

namespace dse {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using ::testing::AllOf;
using ::testing::HasSubstr;
using ::testing::StartsWith;
using ::testing::ThrowsMessage;

class JsonFile : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::path(::testing::TempDir()) /
           ("dse_json_file_test_" +
            std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  std::string write(const std::string& name, const std::string& bytes) {
    const std::string path = (dir_ / name).string();
    std::ofstream(path, std::ios::binary) << bytes;
    return path;
  }
  fs::path dir_;
};

auto throws(const std::string& start, const std::string& message) {
  return ThrowsMessage<std::invalid_argument>(AllOf(StartsWith(start), HasSubstr(message)));
}

TEST_F(JsonFile, AGoodFileParses) {
  const json doc = read_json_file(write("good.json", R"({"a": [1, {"b": "é"}], "c": null})"));
  EXPECT_EQ(doc.at("a").at(1).at("b"), "é");
  EXPECT_TRUE(doc.at("c").is_null());
}

TEST_F(JsonFile, FilesThatAreNoJsonTextAreRefusedByName) {
  const std::string missing = (dir_ / "nope.json").string();
  EXPECT_THAT([&] { read_json_file(missing); },
              throws(missing + ": ", "cannot read the file: No such file or directory"));
  const std::string folder = (dir_ / "folder.json").string();
  fs::create_directories(folder);
  EXPECT_THAT([&] { read_json_file(folder); }, throws(folder + ": ", "is a directory, not a file"));
  const std::string empty = write("empty.json", "");
  EXPECT_THAT([&] { read_json_file(empty); }, throws(empty + ": ", "is empty (0 bytes)"));
  const std::string latin1 = write("latin1.json", "{\"name\":\n \"caf\xe9\"}");
  EXPECT_THAT([&] { read_json_file(latin1); },
              throws(latin1 + ": ", "is not UTF-8 text: byte 0xe9 at line 2, column 6"));
  const std::string malformed = write("malformed.json", "{\"a\": ");
  EXPECT_THAT([&] { read_json_file(malformed); }, throws(malformed + ": ", "malformed JSON"));
}

TEST(Utf8, AcceptsEveryScalarValueAndRefusesWhatRfc3629Forbids) {
  EXPECT_EQ(utf8_error("plain \xc3\xa9 \xe2\x82\xac \xf0\x9f\x9a\x97 \xf4\x8f\xbf\xbf"), "");
  const std::vector<std::pair<std::string, std::string>> bad = {
      {"\xc0\xaf", "byte 0xc0 at line 1, column 1"},    // overlong "/"
      {"\xe0\x80\xaf", "byte 0xe0"},                    // overlong, three bytes
      {"\xed\xa0\x80", "byte 0xed"},                    // a UTF-16 surrogate
      {"\xf4\x90\x80\x80", "byte 0xf4"},                // above U+10FFFF
      {"ab\xe2\x82", "byte 0xe2 at line 1, column 3"},  // truncated at the end
      {"\x80", "byte 0x80"},                            // a lone continuation byte
      {"a\nb\xff", "byte 0xff at line 2, column 2"},
  };
  for (const auto& [text, message] : bad) EXPECT_THAT(utf8_error(text), HasSubstr(message));
}

TEST(ParseJsonText, ADuplicateKeyIsRefusedWithItsPlace) {
  EXPECT_THAT([] { parse_json_text(R"({"version": 1, "version": 2})", "doc"); },
              throws("doc: ", "duplicate key \"version\" in the top-level object"));
  EXPECT_THAT(
      [] { parse_json_text(R"({"lanes": [{"id": 1}, {"id": 2, "w": 3, "id": 4}]})", "doc"); },
      throws("doc: ", "duplicate key \"id\" in lanes[1]"));
  EXPECT_THAT([] { parse_json_text(R"({"a": [0, {"b": {"c": 1, "c": 2}}]})", "doc"); },
              throws("doc: ", "duplicate key \"c\" in a[1].b"));
  // Equal keys in different objects are no duplicates.
  EXPECT_NO_THROW(parse_json_text(R"([{"id": 1}, {"id": 2, "x": {"id": 3}}])", "doc"));
}

TEST(ParseJsonText, NestingBeyondTheLimitIsRefusedBeforeItIsBuilt) {
  const auto nested = [](int depth) { return std::string(depth, '[') + std::string(depth, ']'); };
  EXPECT_NO_THROW(parse_json_text(nested(kMaxJsonDepth), "doc"));
  EXPECT_THAT(
      [&] { parse_json_text(nested(kMaxJsonDepth + 1), "doc"); },
      throws("doc: ", "arrays and objects nest deeper than 64 levels (at [0][0][0]...[0][0])"));
  // A million levels: refused at level 65, never recursed into.
  EXPECT_THAT([&] { parse_json_text(nested(1000000), "doc"); }, throws("doc: ", "deeper than 64"));
  EXPECT_THAT([] { parse_json_text(R"({"a": {"b": [[[[)", "doc"); },
              throws("doc: ", "malformed JSON"));
}

}  // namespace
}  // namespace dse
