"""Prints the module's install directory relative to a prefix (python/CMakeLists.txt):
the platlib path of the posix_prefix scheme, or on Debian (which adds the posix_local
scheme) the dist-packages directory its python3 reads under /usr/local."""
import sysconfig

local = "posix_local" in sysconfig.get_scheme_names()
path = sysconfig.get_path("platlib", "posix_local" if local else "posix_prefix",
                          vars={"platbase": "", "base": ""}).lstrip("/")
if local and path.startswith("local/"):
    path = path[len("local/"):]
print(path)
