# Rewritten by the FMU build with the build's own id; "dev" in a source checkout.
BUILD_ID = "dev"
