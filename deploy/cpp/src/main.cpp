// segtrack_run: track a folder of frames with a network + tracker file and write KITTI MOTS txt.
//
//   segtrack_run --model tracked.pt --frames DIR --out SEQ.txt [--max-frames N] [--threads N]
//                [--device cpu|cuda] [--ops LIB:LIB:...] [--overwrite]
//
// The same txt as `python -m segtrack.deploy.run_tracked` (and `segtrack track`) for the same
// frames: one frame is pushed into the module at a time, every frame it returns is written as
// lines "frame track_id class_id H W rle". The scripted network calls torchvision::nms and
// torchvision::roi_align: their library (and what it needs) is loaded first, from --ops or the
// paths CMake found (SEGTRACK_DEFAULT_OPS).

#include <dlfcn.h>
#include <ATen/Parallel.h>
#include <torch/csrc/jit/runtime/graph_executor.h>
#include <torch/script.h>

#include <algorithm>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <string>
#include <unordered_map>
#include <vector>

#include "frames.h"
#include "rle.h"

#ifndef SEGTRACK_DEFAULT_OPS
#define SEGTRACK_DEFAULT_OPS ""
#endif

namespace fs = std::filesystem;

namespace {

struct Options {
  std::string model;
  std::string frames;
  std::string out;
  std::optional<long> max_frames;
  std::optional<int> threads;
  std::string device = "cpu";
  std::string ops = SEGTRACK_DEFAULT_OPS;
  bool overwrite = false;
};

const char* kUsage =
    "usage: segtrack_run --model TRACKED_PT --frames DIR --out SEQ_TXT [--max-frames N] [--threads N]\n"
    "                    [--device cpu|cuda] [--ops LIB:LIB:...] [--overwrite]\n";

struct UsageError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

long positive(const std::string& flag, const std::string& text) {
  std::size_t used = 0;
  long value = 0;
  try {
    value = std::stol(text, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used != text.size() || value < 1) throw UsageError(flag + " " + text + ": expected a positive integer");
  return value;
}

Options parse(int argc, char** argv) {
  Options o;
  std::unordered_map<std::string, std::string*> text = {
      {"--model", &o.model}, {"--frames", &o.frames}, {"--out", &o.out}, {"--device", &o.device}, {"--ops", &o.ops}};
  for (int i = 1; i < argc; ++i) {
    std::string flag = argv[i];
    if (flag == "--overwrite") {
      o.overwrite = true;
      continue;
    }
    if (flag == "-h" || flag == "--help") {
      std::cout << kUsage;
      std::exit(0);
    }
    if (i + 1 >= argc) throw UsageError(flag + ": expected a value (or unknown option)");
    std::string value = argv[++i];
    if (auto it = text.find(flag); it != text.end()) {
      *it->second = value;
    } else if (flag == "--max-frames") {
      o.max_frames = positive(flag, value);
    } else if (flag == "--threads") {
      o.threads = static_cast<int>(positive(flag, value));
    } else {
      throw UsageError("unknown option " + flag);
    }
  }
  if (o.model.empty() || o.frames.empty() || o.out.empty()) throw UsageError("--model, --frames and --out are required");
  return o;
}

// Load the torchvision operator library and what it needs, in order (":"-separated paths).
void load_operators(const std::string& libraries) {
  std::stringstream list(libraries);
  std::string path;
  while (std::getline(list, path, ':')) {
    if (path.empty()) continue;
    if (!dlopen(path.c_str(), RTLD_NOW | RTLD_GLOBAL)) {
      throw std::runtime_error("cannot load " + path + " (torchvision's operators; pass --ops): " + dlerror());
    }
  }
}

// The txt lines of one emitted frame: masks bool [M, H, W] -> column-major bytes -> RLE.
void write_frame(std::ostream& out, long frame, const c10::Dict<c10::IValue, c10::IValue>& result) {
  at::Tensor ids = result.at("track_ids").toTensor().to(at::kCPU);
  at::Tensor classes = result.at("classes").toTensor().to(at::kCPU);
  at::Tensor masks = result.at("masks").toTensor().to(at::kCPU);
  const std::int64_t height = masks.size(1), width = masks.size(2);
  at::Tensor columns = masks.transpose(1, 2).contiguous().to(at::kByte);  // [M, W, H]
  const auto* id = ids.data_ptr<std::int64_t>();
  const auto* cls = classes.data_ptr<std::int64_t>();
  const auto* pixels = columns.data_ptr<std::uint8_t>();
  for (std::int64_t m = 0; m < masks.size(0); ++m) {
    out << frame << ' ' << id[m] << ' ' << cls[m] << ' ' << height << ' ' << width << ' '
        << segtrack::rle_string(pixels + m * height * width, height * width) << '\n';
  }
}

int run(const Options& o) {
  fs::path out_path(o.out);
  if (fs::exists(out_path) && !o.overwrite) throw UsageError(o.out + " exists; pass --overwrite to replace it");
  if (fs::is_directory(out_path)) throw UsageError("--out " + o.out + " is a folder; expected a .txt file path");
  if (!fs::is_regular_file(o.model)) throw UsageError(o.model + ": model file not found");
  std::vector<segtrack::FrameFile> frames = segtrack::list_frames(o.frames);
  if (o.max_frames && static_cast<long>(frames.size()) > *o.max_frames) frames.resize(*o.max_frames);
  if (o.threads) at::set_num_threads(*o.threads);
  load_operators(o.ops);
  torch::Device device(o.device);

  torch::jit::ExtraFilesMap extra{{"meta.json", ""}};
  torch::jit::Module module = torch::jit::load(o.model, device, extra);
  if (extra["meta.json"].find("\"contents\": \"network+tracker\"") == std::string::npos) {
    throw UsageError(o.model + ": not a network + tracker file (write one with `segtrack export --with-tracker`)");
  }
  module.eval();

  std::ostringstream text;
  long emitted = 0;
  auto write_all = [&](const c10::IValue& results) {
    for (const c10::IValue& item : results.toList()) {
      auto result = item.toGenericDict();
      long position = result.at("position").toTensor().item<std::int64_t>();
      write_frame(text, frames.at(position).index, result);
      ++emitted;
    }
  };
  // No graph optimisation: detection and track counts change every frame, and the profiling
  // executor would re-specialise the graph for each new shape (about 6x slower; same results).
  torch::jit::setGraphExecutorOptimize(false);
  c10::InferenceMode guard;
  auto started = std::chrono::steady_clock::now();
  module.get_method("reset")({});
  int height = -1, width = -1;
  for (const auto& frame : frames) {
    segtrack::Image image = segtrack::read_image(frame.path);
    if (height < 0) {
      height = image.height;
      width = image.width;
    } else if (image.height != height || image.width != width) {
      throw std::runtime_error(frame.path.string() + ": " + std::to_string(image.width) + "x" + std::to_string(image.height) +
                               " but the sequence's frames are " + std::to_string(width) + "x" + std::to_string(height));
    }
    // from_blob borrows image.rgb; the module copies what it keeps, clone() makes that explicit here too.
    at::Tensor hwc = torch::from_blob(image.rgb.data(), {1, image.height, image.width, 3}, at::kByte).clone();
    at::Tensor chw = hwc.permute({0, 3, 1, 2}).to(device);
    write_all(module.forward({chw}));
  }
  write_all(module.get_method("finish")({}));
  double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();

  // Atomic: a temporary file beside the output, renamed at the end.
  fs::path tmp = out_path.parent_path() / ("." + out_path.filename().string() + ".tmp");
  {
    std::ofstream file(tmp, std::ios::binary | std::ios::trunc);
    if (!file) throw std::runtime_error(tmp.string() + ": cannot write");
    file << text.str();
    if (!file.flush()) throw std::runtime_error(tmp.string() + ": write failed");
  }
  fs::rename(tmp, out_path);
  std::string body = text.str();
  long lines = static_cast<long>(std::count(body.begin(), body.end(), '\n'));
  std::printf("wrote %s: %ld frames, %ld objects, %.2f frames/s\n", o.out.c_str(), emitted, lines,
              seconds > 0 ? emitted / seconds : 0.0);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    return run(parse(argc, argv));
  } catch (const UsageError& err) {
    std::cerr << "segtrack_run: error: " << err.what() << "\n" << kUsage;
    return 2;
  } catch (const c10::Error& err) {
    std::cerr << "segtrack_run: error: " << err.what_without_backtrace() << "\n";
    return 2;
  } catch (const std::exception& err) {
    std::cerr << "segtrack_run: error: " << err.what() << "\n";
    return 2;
  }
}
