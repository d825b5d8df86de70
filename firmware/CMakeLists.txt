# PHSB VCU firmware: the portable core (static library, shared library for the Python
# rig and tests) and the host program. Cross builds: cmake/arm-none-eabi.cmake.
cmake_minimum_required(VERSION 3.16)
project(phsb_vcu C)

set(CMAKE_C_STANDARD 99)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
set(CMAKE_C_FLAGS_RELEASE "-O2")

set(VCU_WARNINGS -Wall -Wextra -Werror -pedantic -Wconversion -Wsign-conversion
    -Wshadow -Wstrict-prototypes -Wmissing-prototypes -Wcast-qual -Wundef)

set(CORE_DIR ${CMAKE_CURRENT_SOURCE_DIR}/vcu_c/core)
set(VCU_CORE_SOURCES
  ${CORE_DIR}/vcu_calib.c
  ${CORE_DIR}/vcu_can.c
  ${CORE_DIR}/vcu_e2e.c
  ${CORE_DIR}/vcu_energy.c
  ${CORE_DIR}/vcu_safety.c
  ${CORE_DIR}/vcu_split.c
  ${CORE_DIR}/vcu_step.c
  ${CORE_DIR}/gen/phsb_can.c
  ${CORE_DIR}/gen/vcu_maps_gen.c)

# The core must hold no floating point: on x86-64 forbid the FP registers; on any
# target the symbol check below is what proves it (soft-float helpers would link).
set(VCU_CORE_FLAGS ${VCU_WARNINGS})
if(CMAKE_C_COMPILER_ID STREQUAL "GNU" AND CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64")
  list(APPEND VCU_CORE_FLAGS -mgeneral-regs-only)
endif()
# The call graph of every core object, checked for recursion.
if(CMAKE_C_COMPILER_ID STREQUAL "GNU")
  list(APPEND VCU_CORE_FLAGS -fcallgraph-info)
endif()

add_library(vcu_core STATIC ${VCU_CORE_SOURCES})
target_include_directories(vcu_core PUBLIC ${CORE_DIR})
target_compile_options(vcu_core PRIVATE ${VCU_CORE_FLAGS})

find_package(Python3 COMPONENTS Interpreter)
add_custom_command(TARGET vcu_core POST_BUILD
  COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/tools/check_core.py
          --nm ${CMAKE_NM} --lib $<TARGET_FILE:vcu_core>
          --ci-dir ${CMAKE_CURRENT_BINARY_DIR}/CMakeFiles/vcu_core.dir
  COMMENT "Checking the core for floating point, heap use and recursion"
  VERBATIM)

option(VCU_COVERAGE "instrument libvcu.so for gcov (make coverage)" OFF)
# ASan + UBSan in libvcu.so for the Python suite (make sanitize). Fatal at the first
# report, frame pointers kept for the stacks. A host process without the runtime
# loads it with LD_PRELOAD of the compiler's libasan.so.
option(VCU_SANITIZE "build libvcu.so with AddressSanitizer and UBSan (make sanitize)" OFF)

if(NOT CMAKE_CROSSCOMPILING)
  # Shared library for the Python binding (pyhil.controller) and the tests. It alone also
  # holds the test-only accessors (vcu_c/test, vcu_test_* symbols): never the static
  # core, the ports or the MCU image (tests/test_core_branches.py checks the symbols).
  add_library(vcu SHARED ${VCU_CORE_SOURCES} vcu_c/test/vcu_test_api.c)
  target_include_directories(vcu PUBLIC ${CORE_DIR})
  target_compile_options(vcu PRIVATE ${VCU_WARNINGS})
  if(VCU_COVERAGE)
    target_compile_options(vcu PRIVATE --coverage -O0)
    target_link_options(vcu PRIVATE --coverage)
  endif()
  if(VCU_SANITIZE)
    target_compile_options(vcu PRIVATE -fsanitize=address,undefined -fno-sanitize-recover=all
                           -fno-omit-frame-pointer -g -O1)
    target_link_options(vcu PRIVATE -fsanitize=address,undefined)
  endif()

  # Host program: replays recorded signal vectors through the core.
  add_executable(vcu_replay vcu_c/port/linux/replay_main.c)
  target_link_libraries(vcu_replay PRIVATE vcu_core)
  target_compile_options(vcu_replay PRIVATE ${VCU_WARNINGS})

  # The controller on SocketCAN (docs/hil.md). GNU extensions for the socket API.
  add_executable(vcu_program vcu_c/port/linux/vcu_main.c vcu_c/port/linux/hal_linux.c)
  target_include_directories(vcu_program PRIVATE vcu_c/port vcu_c/port/linux)
  target_link_libraries(vcu_program PRIVATE vcu_core)
  target_compile_options(vcu_program PRIVATE -Wall -Wextra -Werror -Wconversion -Wsign-conversion)
  set_target_properties(vcu_program PROPERTIES OUTPUT_NAME vcu C_EXTENSIONS ON)

  # Golden-vector runner, host side (docs/porting.md).
  add_executable(vcu_golden vcu_c/port/golden/golden_run.c vcu_c/port/linux/golden_host.c)
  target_include_directories(vcu_golden PRIVATE vcu_c/port/golden)
  target_link_libraries(vcu_golden PRIVATE vcu_core)
  target_compile_options(vcu_golden PRIVATE ${VCU_WARNINGS})
elseif(VCU_CPU STREQUAL "cortex-m4")
  # Bare-metal image for QEMU's mps2-an386: the golden-vector runner over semihosting.
  set(MCU_DIR ${CMAKE_CURRENT_SOURCE_DIR}/vcu_c/port/mcu)
  add_executable(vcu_golden_mcu.elf vcu_c/port/golden/golden_run.c ${MCU_DIR}/golden_mcu.c
                 ${MCU_DIR}/semihost.c ${MCU_DIR}/startup.c)
  target_include_directories(vcu_golden_mcu.elf PRIVATE vcu_c/port/golden ${MCU_DIR})
  target_link_libraries(vcu_golden_mcu.elf PRIVATE vcu_core c gcc)
  target_compile_options(vcu_golden_mcu.elf PRIVATE ${VCU_WARNINGS})
  target_link_options(vcu_golden_mcu.elf PRIVATE -T${MCU_DIR}/mps2_an386.ld -nostartfiles -nostdlib
                      -Wl,--gc-sections)
  add_custom_command(TARGET vcu_golden_mcu.elf POST_BUILD
    COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/tools/check_core.py
            --nm ${CMAKE_NM} --image $<TARGET_FILE:vcu_golden_mcu.elf>
    COMMENT "Checking the MCU image for floating-point helpers"
    VERBATIM)
endif()
