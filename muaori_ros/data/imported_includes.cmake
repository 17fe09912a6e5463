# Injected by `muaori ros setup` (CMAKE_PROJECT_INCLUDE) when muaori_msgs is built against the
# ROS 2 wheels from PyPI. Their exported CMake targets name the Python and NumPy include
# folders of the image they were built in (/opt/python/cp311-cp311/...), which do not exist
# here, and CMake's generate step refuses such targets. At the end of the top-level
# CMakeLists this points every missing one at this interpreter's own folder; nothing outside
# the build is changed.
function(muaori_fix_imported_includes)
  get_property(targets DIRECTORY "${CMAKE_SOURCE_DIR}" PROPERTY IMPORTED_TARGETS)
  foreach(target IN LISTS targets)
    get_target_property(dirs ${target} INTERFACE_INCLUDE_DIRECTORIES)
    if(NOT dirs)
      continue()
    endif()
    set(fixed "")
    foreach(dir IN LISTS dirs)
      if(NOT EXISTS "${dir}")
        if(dir MATCHES "/include/python3\\.[0-9]+$")
          set(dir "${MUAORI_PYTHON_INCLUDE}")
        elseif(dir MATCHES "/numpy/(_core|core)/include$")
          set(dir "${MUAORI_NUMPY_INCLUDE}")
        endif()
      endif()
      list(APPEND fixed "${dir}")
    endforeach()
    set_target_properties(${target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${fixed}")
  endforeach()
endfunction()
cmake_language(DEFER DIRECTORY "${CMAKE_SOURCE_DIR}" CALL muaori_fix_imported_includes)
