// libFuzzer target: the shared JSON reader every C++ loader goes through (parse_json_text:
// UTF-8 check, nesting limit, duplicate keys, nlohmann parse). Any input must parse or be
// refused with std::invalid_argument.
#include <cstddef>
#include <cstdint>
#include <stdexcept>
#include <string>

#include "dse/json_file.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    (void)dse::parse_json_text(text, "fuzz.json");
  } catch (const std::invalid_argument&) {
  }
  return 0;
}
