# The compiled core (src/core, C++17): built by scikit-build-core when the package is installed,
# as the extension module bilateral._core (nanobind). No JIT at run time.
cmake_minimum_required(VERSION 3.18...3.30)
project(${SKBUILD_PROJECT_NAME} LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

find_package(Python 3.11 REQUIRED COMPONENTS Interpreter Development.Module)
find_package(nanobind CONFIG REQUIRED)

# NOMINSIZE: nanobind would build with -Os (about 20 % slower per step)
nanobind_add_module(_core NOMINSIZE NB_STATIC src/core/bindings.cpp)
target_compile_options(_core PRIVATE -Wall -Wextra -Werror -Wpedantic)

option(BILATERAL_SANITIZE "build the core with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
if(BILATERAL_SANITIZE)
  target_compile_options(_core PRIVATE -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer)
  target_link_options(_core PRIVATE -fsanitize=address,undefined)
endif()

install(TARGETS _core LIBRARY DESTINATION bilateral)
