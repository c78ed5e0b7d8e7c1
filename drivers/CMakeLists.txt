add_subdirectory(scip)
add_subdirectory(transport)
add_subdirectory(utm30lx)
add_subdirectory(ptu)
