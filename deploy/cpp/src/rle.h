// COCO compressed RLE (the counts string pycocotools writes) of a binary mask.
#pragma once

#include <cstdint>
#include <string>

namespace segtrack {

// `column_major` holds the mask's height * width pixels column by column (0 / non-zero), i.e.
// a [W, H] row-major array; runs start with background. Returns pycocotools' counts string.
std::string rle_string(const std::uint8_t* column_major, std::int64_t count);

}  // namespace segtrack
