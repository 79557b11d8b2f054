# The lgdkit C++ runner: loads a `lgdkit export` TorchScript artifact with libtorch and prints grasps as JSON.
#
#   cmake -S export -B export/build -DCMAKE_BUILD_TYPE=Release
#   cmake --build export/build
#   export/build/lgd_runner export/lgd.ts image.ppm "grasp the mug handle"
#
# libtorch comes from the installed torch wheel (its headers, libraries and TorchConfig.cmake), found through
# the Python interpreter (an activated virtual environment first, or -DPython3_EXECUTABLE=...), unless
# Torch_DIR or CMAKE_PREFIX_PATH already point at a libtorch. OpenCV (for PNG/JPEG/... input) is used when
# cmake finds it; otherwise the runner reads binary PPM/PGM with its own small loader.
cmake_minimum_required(VERSION 3.18)
project(lgd_runner LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release)
endif()

find_package(Torch QUIET)
if(NOT Torch_FOUND)
  set(Python3_FIND_VIRTUALENV FIRST)
  find_package(Python3 COMPONENTS Interpreter REQUIRED)
  execute_process(
    COMMAND "${Python3_EXECUTABLE}" -c "import torch, sys; sys.stdout.write(torch.utils.cmake_prefix_path)"
    OUTPUT_VARIABLE LGD_TORCH_CMAKE_PREFIX
    RESULT_VARIABLE LGD_TORCH_RC
    ERROR_QUIET)
  if(NOT LGD_TORCH_RC EQUAL 0)
    message(FATAL_ERROR "${Python3_EXECUTABLE} cannot import torch: activate lgdkit's environment or pass "
                        "-DPython3_EXECUTABLE=/path/to/.venv/bin/python (or -DTorch_DIR=.../share/cmake/Torch).")
  endif()
  list(APPEND CMAKE_PREFIX_PATH "${LGD_TORCH_CMAKE_PREFIX}")
  find_package(Torch REQUIRED)
endif()
message(STATUS "lgd_runner: libtorch from ${TORCH_INSTALL_PREFIX}")

option(LGD_USE_OPENCV "read PNG/JPEG/... with OpenCV when cmake finds it" ON)
if(LGD_USE_OPENCV)
  find_package(OpenCV QUIET COMPONENTS core imgcodecs imgproc)
endif()

add_executable(lgd_runner lgd_runner.cpp)
target_link_libraries(lgd_runner PRIVATE ${TORCH_LIBRARIES})
# Run from the build tree or an install without LD_LIBRARY_PATH: libtorch's folder goes into the rpath.
set_target_properties(lgd_runner PROPERTIES INSTALL_RPATH "${TORCH_INSTALL_PREFIX}/lib")
if(OpenCV_FOUND)
  message(STATUS "lgd_runner: images through OpenCV ${OpenCV_VERSION}")
  target_compile_definitions(lgd_runner PRIVATE LGD_WITH_OPENCV=1)
  target_include_directories(lgd_runner PRIVATE ${OpenCV_INCLUDE_DIRS})
  target_link_libraries(lgd_runner PRIVATE ${OpenCV_LIBS})
else()
  message(STATUS "lgd_runner: OpenCV not found; images must be binary PPM (P6) or PGM (P5)")
endif()

install(TARGETS lgd_runner RUNTIME DESTINATION bin)
