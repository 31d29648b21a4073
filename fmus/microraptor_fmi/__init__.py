"""FMI glue shared by every FMU of the project (bundled into each FMU as ``microraptor_fmi``)."""
