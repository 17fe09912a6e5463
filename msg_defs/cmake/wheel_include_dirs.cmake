# The ROS 2 wheels from PyPI export CMake targets that name the Python and NumPy include
# folders of the image they were built in (/opt/python/cp311-cp311/...). Those folders do not
# exist on a user's machine, and CMake's generate step refuses a target that names a missing
# include folder. At the end of this package's CMakeLists, every such folder of an imported
# target is pointed at the interpreter's own (found here); nothing outside this build changes.
# With a system ROS 2 every folder exists and this changes nothing. This is what lets both
# `muaori ros setup` and a plain `colcon build` build muaori_msgs against the wheels.
find_package(Python3 REQUIRED COMPONENTS Interpreter Development NumPy)

function(muaori_fix_imported_include_dirs)
  get_property(targets DIRECTORY "${CMAKE_CURRENT_SOURCE_DIR}" PROPERTY IMPORTED_TARGETS)
  foreach(target IN LISTS targets)
    get_target_property(dirs ${target} INTERFACE_INCLUDE_DIRECTORIES)
    if(NOT dirs)
      continue()
    endif()
    set(fixed "")
    set(changed FALSE)
    foreach(dir IN LISTS dirs)
      if(NOT EXISTS "${dir}")
        if(dir MATCHES "/include/python3\\.[0-9]+$")
          set(dir "${Python3_INCLUDE_DIRS}")
          set(changed TRUE)
        elseif(dir MATCHES "/numpy/(_core|core)/include$")
          set(dir "${Python3_NumPy_INCLUDE_DIRS}")
          set(changed TRUE)
        endif()
      endif()
      list(APPEND fixed "${dir}")
    endforeach()
    if(changed)
      set_target_properties(${target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${fixed}")
    endif()
  endforeach()
endfunction()
cmake_language(DEFER DIRECTORY "${CMAKE_CURRENT_SOURCE_DIR}" CALL muaori_fix_imported_include_dirs)
