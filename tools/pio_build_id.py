# PlatformIO pre-script: the build id in the firmware's hello is the commit it is built from, as
# in CMakeLists.txt (0 outside git). Only firmware.cpp sees it, so a new commit recompiles one file.
import subprocess

Import("env")  # type: ignore[name-defined]  # noqa: F821  (SCons)

try:
    head = subprocess.run(["git", "rev-parse", "--short=8", "HEAD"], cwd=env.subst("$PROJECT_DIR"),  # noqa: F821
                          capture_output=True, text=True, check=False).stdout.strip()
except OSError:
    head = ""
if head and all(c in "0123456789abcdef" for c in head):
    define = ("HTETRO_BUILD_ID", f"0x{head}ul")

    def with_build_id(node_env, node):
        return node_env.Object(node, CPPDEFINES=[*list(node_env.get("CPPDEFINES", [])), define])

    env.AddBuildMiddleware(with_build_id, "*/core/firmware.cpp")  # noqa: F821
