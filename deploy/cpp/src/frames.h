// Frames of a folder: which files, in which order, and their RGB pixels (libpng / libjpeg).
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace segtrack {

struct FrameFile {
  long index;                  // frame index written to the txt
  std::filesystem::path path;  // the image file
};

// Image files (.png, .jpg, .jpeg) of `folder` in frame order: with all names numeric
// (000000.png) the number is the frame index, else natural order (frame2 < frame10), 0, 1, ...
// (the rule of segtrack's image folder source). Throws std::runtime_error naming the folder.
std::vector<FrameFile> list_frames(const std::filesystem::path& folder);

struct Image {
  int height = 0;
  int width = 0;
  std::vector<std::uint8_t> rgb;  // height * width * 3, row-major RGB
};

// Decode a PNG (8 or 16 bit, grey / palette / alpha converted to RGB) or JPEG file.
// Throws std::runtime_error naming the file.
Image read_image(const std::filesystem::path& path);

}  // namespace segtrack
