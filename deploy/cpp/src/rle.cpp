#include "rle.h"

#include <vector>

namespace segtrack {

std::string rle_string(const std::uint8_t* pixels, std::int64_t count) {
  std::vector<std::int64_t> runs;
  std::uint8_t value = 0;  // the first run counts background pixels (possibly 0 of them)
  std::int64_t run = 0;
  for (std::int64_t i = 0; i < count; ++i) {
    std::uint8_t p = pixels[i] ? 1 : 0;
    if (p != value) {
      runs.push_back(run);
      run = 0;
      value = p;
    }
    ++run;
  }
  runs.push_back(run);
  std::string out;
  for (std::size_t i = 0; i < runs.size(); ++i) {
    // From the third run on, store the difference to the run two before; then 5-bit groups,
    // low first, with 0x20 marking "more follows" and 0x10 the sign of the last group.
    std::int64_t x = runs[i] - (i > 2 ? runs[i - 2] : 0);
    bool more = true;
    while (more) {
      std::int64_t c = x & 0x1f;
      x >>= 5;  // arithmetic shift: negative differences keep their sign
      more = (c & 0x10) ? x != -1 : x != 0;
      if (more) c |= 0x20;
      out.push_back(static_cast<char>(c + 48));
    }
  }
  return out;
}

}  // namespace segtrack
