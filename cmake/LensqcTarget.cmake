# Common compile options for every lensqc target.
function(lensqc_target_options target)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wpedantic)
  if(LENSQC_WERROR)
    target_compile_options(${target} PRIVATE -Werror)
  endif()
endfunction()
