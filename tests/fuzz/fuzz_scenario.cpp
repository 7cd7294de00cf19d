// libFuzzer target: the scenario JSON reader (Scenario::from_json). Any input must either load
// or be refused with std::invalid_argument; anything else (another exception, a crash, a
// sanitizer report, a hang) is a bug. `make fuzz` runs it on tests/fuzz/corpus/scenario.
#include <cstddef>
#include <cstdint>
#include <stdexcept>
#include <string>

#include "dse/scenario.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    const dse::Scenario sc = dse::Scenario::from_json(text);
    (void)sc.to_json();  // a loaded scenario must also write back
  } catch (const std::invalid_argument&) {
  }
  return 0;
}
