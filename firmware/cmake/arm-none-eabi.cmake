# Cross toolchain: Debian's gcc-arm-none-eabi (+ libnewlib-arm-none-eabi).
# VCU_CPU selects the core: cortex-m4 (default) or cortex-m0plus.
set(CMAKE_SYSTEM_NAME Generic)
set(CMAKE_SYSTEM_PROCESSOR arm)
set(CMAKE_C_COMPILER arm-none-eabi-gcc)
set(CMAKE_AR arm-none-eabi-ar)
set(CMAKE_NM arm-none-eabi-nm)
set(CMAKE_TRY_COMPILE_TARGET_TYPE STATIC_LIBRARY)
if(NOT VCU_CPU)
  set(VCU_CPU cortex-m4)
endif()
set(CMAKE_C_FLAGS_INIT "-mcpu=${VCU_CPU} -mthumb -mfloat-abi=soft -ffunction-sections -fdata-sections")
