# The wheel's compiled part (scikit-build-core runs this; see pyproject.toml and README "Installing"):
# the runtime library (what twip_codegen/model/build.py compiles at first use) and the one-state CPython
# extension, into twip_codegen/_prebuilt/.  Sources and flags are not listed here: they come from
# build.py's functions through twip_codegen/_buildspec.py, so a change there (a new source, other
# flags, another lane build) is what the wheel builds.  Editable installs set TWIP_PREBUILT=OFF and
# keep the first-use compile (pyproject.toml, [[tool.scikit-build.overrides]]).
cmake_minimum_required(VERSION 3.18)
project(twip_codegen LANGUAGES C)

option(TWIP_PREBUILT "Build the runtime library and extension into the wheel" ON)
if(NOT TWIP_PREBUILT)
  return()
endif()

find_package(Python COMPONENTS Interpreter Development.Module REQUIRED)

# Only build.py's flags: no -O3/-DNDEBUG of CMake's build types.
foreach(config "" _RELEASE _DEBUG _RELWITHDEBINFO _MINSIZEREL)
  set(CMAKE_C_FLAGS${config} "")
  set(CMAKE_SHARED_LINKER_FLAGS${config} "")
  set(CMAKE_MODULE_LINKER_FLAGS${config} "")
endforeach()

set(spec_file "${CMAKE_CURRENT_BINARY_DIR}/twip_buildspec.cmake")
set(buildspec "${CMAKE_CURRENT_SOURCE_DIR}/twip_codegen/_buildspec.py")
execute_process(COMMAND "${Python_EXECUTABLE}" "${buildspec}" spec "${spec_file}"
                RESULT_VARIABLE spec_rc ERROR_VARIABLE spec_err)
if(NOT spec_rc EQUAL 0)
  message(FATAL_ERROR "twip_codegen/_buildspec.py failed: ${spec_err}")
endif()
include("${spec_file}")
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${TWIP_SPEC_INPUTS})

# The lane kernels, once per lane build, each with its own flags.
math(EXPR last_lane "${TWIP_LANE_BUILDS} - 1")
set(lane_objects)
foreach(n RANGE ${last_lane})
  add_library(twip_lanes${n} OBJECT ${TWIP_LANES_SOURCES})
  target_include_directories(twip_lanes${n} PRIVATE "${TWIP_INCLUDE}")
  target_compile_options(twip_lanes${n} PRIVATE ${TWIP_LANE_FLAGS_${n}})
  set_target_properties(twip_lanes${n} PROPERTIES POSITION_INDEPENDENT_CODE ON)
  list(APPEND lane_objects $<TARGET_OBJECTS:twip_lanes${n}>)
endforeach()

# The runtime library, loaded with ctypes (libtwip.so / libtwip.dylib / twip.dll).
add_library(twip SHARED ${TWIP_RUNTIME_SOURCES} ${lane_objects})
target_include_directories(twip PRIVATE "${TWIP_INCLUDE}")
target_compile_options(twip PRIVATE ${TWIP_RUNTIME_FLAGS})
target_link_options(twip PRIVATE ${TWIP_RUNTIME_FLAGS})
find_library(MATH_LIBRARY m)
if(MATH_LIBRARY)
  target_link_libraries(twip PRIVATE ${MATH_LIBRARY})
endif()
if(NOT CMAKE_CROSSCOMPILING)
  # build.py's NaN-guard self-test: a library whose flags drop the check of non-finite values
  # never enters the wheel.
  add_custom_command(TARGET twip POST_BUILD
                     COMMAND "${Python_EXECUTABLE}" "${buildspec}" selftest "$<TARGET_FILE:twip>"
                     VERBATIM)
endif()

# The one-state extension (csrc/fastcall.c), imported as _twip_fastcall.
Python_add_library(_twip_fastcall MODULE WITH_SOABI ${TWIP_FAST_SOURCES})
target_include_directories(_twip_fastcall PRIVATE "${TWIP_INCLUDE}")
target_compile_options(_twip_fastcall PRIVATE ${TWIP_FAST_FLAGS})
target_link_options(_twip_fastcall PRIVATE ${TWIP_FAST_FLAGS})
if(MATH_LIBRARY)
  target_link_libraries(_twip_fastcall PRIVATE ${MATH_LIBRARY})
endif()

# The repository keeps generated/ at the top; the wheel carries it inside the package.
install(DIRECTORY generated/ DESTINATION twip_codegen/_generated)
# The example scripts (examples/*.py), as package data: python -m pip show -f twip-codegen lists them.
install(DIRECTORY examples/ DESTINATION twip_codegen/examples FILES_MATCHING PATTERN "*.py" PATTERN "*.rst")
install(TARGETS twip _twip_fastcall
        LIBRARY DESTINATION twip_codegen/_prebuilt
        RUNTIME DESTINATION twip_codegen/_prebuilt
        ARCHIVE DESTINATION twip_codegen/_prebuilt)    # (the import library on Windows)
# prebuilt.json (the keys native.py checks before using these files) and their sidecars.
install(CODE "execute_process(COMMAND \"${Python_EXECUTABLE}\" \"${buildspec}\" record
                              \"\${CMAKE_INSTALL_PREFIX}/twip_codegen/_prebuilt\"
                              RESULT_VARIABLE rc)
              if(NOT rc EQUAL 0)
                message(FATAL_ERROR \"twip_codegen/_buildspec.py record failed\")
              endif()")
