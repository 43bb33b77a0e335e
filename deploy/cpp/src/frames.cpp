#include "frames.h"

#include <jpeglib.h>
#include <png.h>

#include <algorithm>
#include <csetjmp>
#include <cstdio>
#include <map>
#include <memory>
#include <stdexcept>
#include <variant>

namespace segtrack {
namespace fs = std::filesystem;

namespace {

std::string lower(std::string text) {
  std::transform(text.begin(), text.end(), text.begin(), [](unsigned char c) { return std::tolower(c); });
  return text;
}

bool all_digits(const std::string& text) {
  return !text.empty() && std::all_of(text.begin(), text.end(), [](unsigned char c) { return std::isdigit(c); });
}

// Natural sort key: runs of digits compare as numbers, the rest case-insensitively.
using Part = std::variant<long long, std::string>;
std::vector<Part> natural_key(const std::string& name) {
  std::vector<Part> parts;
  std::size_t i = 0;
  while (i < name.size()) {
    std::size_t j = i;
    bool digit = std::isdigit(static_cast<unsigned char>(name[i]));
    while (j < name.size() && static_cast<bool>(std::isdigit(static_cast<unsigned char>(name[j]))) == digit) ++j;
    std::string run = name.substr(i, j - i);
    if (digit) parts.emplace_back(std::stoll(run)); else parts.emplace_back(lower(run));
    i = j;
  }
  return parts;
}

bool natural_less(const std::vector<Part>& a, const std::vector<Part>& b) {
  // As Python compares lists: element by element; a number against text is not comparable there
  // (segtrack's names are alike in practice), here numbers come first.
  for (std::size_t i = 0; i < std::min(a.size(), b.size()); ++i) {
    if (a[i] != b[i]) return a[i] < b[i];
  }
  return a.size() < b.size();
}

struct FileCloser {
  void operator()(std::FILE* f) const { if (f) std::fclose(f); }
};
using File = std::unique_ptr<std::FILE, FileCloser>;

File open_file(const fs::path& path) {
  File file(std::fopen(path.c_str(), "rb"));
  if (!file) throw std::runtime_error(path.string() + ": cannot open the image file");
  return file;
}

Image read_png(const fs::path& path) {
  File file = open_file(path);
  png_structp png = png_create_read_struct(PNG_LIBPNG_VER_STRING, nullptr, nullptr, nullptr);
  png_infop info = png ? png_create_info_struct(png) : nullptr;
  if (!png || !info) {
    png_destroy_read_struct(&png, &info, nullptr);
    throw std::runtime_error(path.string() + ": libpng could not start");
  }
  Image image;
  std::vector<png_bytep> rows;
  if (setjmp(png_jmpbuf(png))) {
    png_destroy_read_struct(&png, &info, nullptr);
    throw std::runtime_error(path.string() + ": cannot decode the PNG file");
  }
  png_init_io(png, file.get());
  png_read_info(png, info);
  png_set_expand(png);        // palette / low-bit grey -> 8 bit, tRNS -> alpha
  png_set_strip_16(png);      // 16 bit -> 8 bit
  png_set_strip_alpha(png);
  png_set_gray_to_rgb(png);
  png_read_update_info(png, info);
  image.width = static_cast<int>(png_get_image_width(png, info));
  image.height = static_cast<int>(png_get_image_height(png, info));
  if (png_get_rowbytes(png, info) != static_cast<std::size_t>(image.width) * 3) {
    png_destroy_read_struct(&png, &info, nullptr);
    throw std::runtime_error(path.string() + ": unexpected PNG layout after conversion to RGB");
  }
  image.rgb.resize(static_cast<std::size_t>(image.height) * image.width * 3);
  rows.resize(image.height);
  for (int y = 0; y < image.height; ++y) rows[y] = image.rgb.data() + static_cast<std::size_t>(y) * image.width * 3;
  png_read_image(png, rows.data());
  png_read_end(png, nullptr);
  png_destroy_read_struct(&png, &info, nullptr);
  return image;
}

struct JpegError {
  jpeg_error_mgr manager;
  std::jmp_buf jump;
};

void jpeg_fail(j_common_ptr info) {
  std::longjmp(reinterpret_cast<JpegError*>(info->err)->jump, 1);
}

Image read_jpeg(const fs::path& path) {
  File file = open_file(path);
  jpeg_decompress_struct info;
  JpegError error;
  info.err = jpeg_std_error(&error.manager);
  error.manager.error_exit = jpeg_fail;
  Image image;
  if (setjmp(error.jump)) {
    jpeg_destroy_decompress(&info);
    throw std::runtime_error(path.string() + ": cannot decode the JPEG file");
  }
  jpeg_create_decompress(&info);
  jpeg_stdio_src(&info, file.get());
  jpeg_read_header(&info, TRUE);
  info.out_color_space = JCS_RGB;
  jpeg_start_decompress(&info);
  image.width = static_cast<int>(info.output_width);
  image.height = static_cast<int>(info.output_height);
  image.rgb.resize(static_cast<std::size_t>(image.height) * image.width * 3);
  while (info.output_scanline < info.output_height) {
    JSAMPROW row = image.rgb.data() + static_cast<std::size_t>(info.output_scanline) * image.width * 3;
    jpeg_read_scanlines(&info, &row, 1);
  }
  jpeg_finish_decompress(&info);
  jpeg_destroy_decompress(&info);
  return image;
}

}  // namespace

std::vector<FrameFile> list_frames(const fs::path& folder) {
  if (!fs::is_directory(folder)) throw std::runtime_error(folder.string() + ": expected a folder of PNG/JPEG frames");
  std::vector<fs::path> files;
  for (const auto& entry : fs::directory_iterator(folder)) {
    std::string ext = lower(entry.path().extension().string());
    if (entry.is_regular_file() && (ext == ".png" || ext == ".jpg" || ext == ".jpeg")) files.push_back(entry.path());
  }
  if (files.empty()) throw std::runtime_error(folder.string() + ": no .png/.jpg/.jpeg files");
  std::vector<FrameFile> frames;
  bool numbered = std::all_of(files.begin(), files.end(), [](const fs::path& p) { return all_digits(p.stem().string()); });
  if (numbered) {
    std::map<long, fs::path> by_index;
    for (const auto& p : files) {
      long index = std::stol(p.stem().string());
      auto [it, fresh] = by_index.emplace(index, p);
      if (!fresh) {
        throw std::runtime_error(folder.string() + ": two files give frame " + std::to_string(index) + ": " +
                                 it->second.filename().string() + " and " + p.filename().string());
      }
    }
    for (const auto& [index, p] : by_index) frames.push_back({index, p});
    return frames;
  }
  std::sort(files.begin(), files.end(), [](const fs::path& a, const fs::path& b) {
    return natural_less(natural_key(a.filename().string()), natural_key(b.filename().string()));
  });
  for (std::size_t i = 0; i < files.size(); ++i) frames.push_back({static_cast<long>(i), files[i]});
  return frames;
}

Image read_image(const fs::path& path) {
  std::string ext = lower(path.extension().string());
  if (ext == ".png") return read_png(path);
  if (ext == ".jpg" || ext == ".jpeg") return read_jpeg(path);
  throw std::runtime_error(path.string() + ": not a .png/.jpg/.jpeg file");
}

}  // namespace segtrack
