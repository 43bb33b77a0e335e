# segtrack_run: run a network + tracker file (segtrack export --with-tracker) over a folder of
# PNG/JPEG frames with libtorch and write KITTI MOTS txt. See README.md.
#
#   cmake -S deploy/cpp -B build/cpp -DSEGTRACK_PYTHON=.venv/bin/python && cmake --build build/cpp -j2
#
# libtorch and torchvision come from the pip wheels of SEGTRACK_PYTHON's environment:
# torch.utils.cmake_prefix_path locates the wheel. Its TorchConfig.cmake is not used by
# default: on a CUDA wheel it needs a full CUDA toolkit (nvcc, nvrtc) even for this CPU program,
# so the targets are built from the wheel's layout (include/, lib/); -DSEGTRACK_TORCH_CONFIG=ON
# uses find_package(Torch) instead where that toolkit exists.
cmake_minimum_required(VERSION 3.18)
project(segtrack_run CXX)

set(SEGTRACK_PYTHON "python3" CACHE STRING "Python whose torch / torchvision wheels to build against")
option(SEGTRACK_TORCH_CONFIG "use torch's own TorchConfig.cmake (needs the CUDA toolkit for a CUDA wheel)" OFF)

execute_process(
  COMMAND "${SEGTRACK_PYTHON}" -c
    "import os, sysconfig, torch, torchvision; prefix = torch.utils.cmake_prefix_path; root = os.path.dirname(torch.__file__); lib = sysconfig.get_config_var('LDLIBRARY') or ''; libdir = sysconfig.get_config_var('LIBDIR') or ''; ops = [os.path.join(os.path.dirname(torchvision.__file__), n) for n in ('_C_stable.so', '_C.so')]; print(prefix); print(root); print(int(torch._C._GLIBCXX_USE_CXX11_ABI)); print(next((p for p in ops if os.path.exists(p)), '')); print(os.path.join(libdir, lib) if lib.endswith('.so') or '.so.' in lib else ''); print(torch.__version__)"
  OUTPUT_VARIABLE _probe RESULT_VARIABLE _probe_rc ERROR_VARIABLE _probe_err OUTPUT_STRIP_TRAILING_WHITESPACE)
if(NOT _probe_rc EQUAL 0)
  message(FATAL_ERROR "SEGTRACK_PYTHON=${SEGTRACK_PYTHON} cannot import torch and torchvision: ${_probe_err}")
endif()
string(REPLACE "\n" ";" _probe "${_probe}")
list(GET _probe 0 TORCH_CMAKE_PREFIX)
list(GET _probe 1 TORCH_ROOT)
list(GET _probe 2 TORCH_CXX11_ABI)
list(GET _probe 3 TORCHVISION_OPS)
list(GET _probe 4 PYTHON_SHARED_LIB)
list(GET _probe 5 TORCH_VERSION_STRING)
message(STATUS "torch ${TORCH_VERSION_STRING} from ${TORCH_CMAKE_PREFIX}")
message(STATUS "torchvision operators: ${TORCHVISION_OPS}")

if(SEGTRACK_TORCH_CONFIG)
  list(APPEND CMAKE_PREFIX_PATH "${TORCH_CMAKE_PREFIX}")
  find_package(Torch REQUIRED)
  set(_torch_libs "${TORCH_LIBRARIES}")
else()
  add_library(segtrack_torch INTERFACE)
  target_include_directories(segtrack_torch INTERFACE "${TORCH_ROOT}/include" "${TORCH_ROOT}/include/torch/csrc/api/include")
  target_compile_definitions(segtrack_torch INTERFACE _GLIBCXX_USE_CXX11_ABI=${TORCH_CXX11_ABI})
  set(_names torch torch_cpu c10)
  if(EXISTS "${TORCH_ROOT}/lib/libtorch_cuda.so")
    list(APPEND _names torch_cuda c10_cuda)  # so that --device cuda works with a CUDA wheel
  endif()
  set(_torch_libs segtrack_torch)
  foreach(_name IN LISTS _names)
    list(APPEND _torch_libs "${TORCH_ROOT}/lib/lib${_name}.so")
  endforeach()
endif()

find_package(PNG REQUIRED)
find_package(JPEG REQUIRED)

add_executable(segtrack_run src/main.cpp src/frames.cpp src/rle.cpp)
set_property(TARGET segtrack_run PROPERTY CXX_STANDARD 20)
set_property(TARGET segtrack_run PROPERTY CXX_STANDARD_REQUIRED ON)
# libtorch's CUDA libraries register themselves at load time: keep them although no symbol is used.
target_link_options(segtrack_run PRIVATE "-Wl,--no-as-needed")
target_link_libraries(segtrack_run PRIVATE ${_torch_libs} PNG::PNG JPEG::JPEG ${CMAKE_DL_LIBS})
set_property(TARGET segtrack_run PROPERTY BUILD_RPATH "${TORCH_ROOT}/lib")
# The wheel's torchvision operator library links libtorch_python, which needs libpython's
# symbols: the program loads these (in this order) before the model, see src/main.cpp.
set(_preload "")
if(PYTHON_SHARED_LIB)
  list(APPEND _preload "${PYTHON_SHARED_LIB}")
endif()
list(APPEND _preload "${TORCH_ROOT}/lib/libtorch_python.so" "${TORCHVISION_OPS}")
string(JOIN ":" _preload_string ${_preload})
target_compile_definitions(segtrack_run PRIVATE SEGTRACK_DEFAULT_OPS="${_preload_string}")
