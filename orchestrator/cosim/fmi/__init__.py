"""FMU files: the modelDescription reader, the unpacking cache, variables, values and ranges."""
