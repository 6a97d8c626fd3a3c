# Build script of the offline native platform: the host's compiler, as PlatformIO's native
# platform (targets exec, upload = run the program, size).
from SCons.Script import AlwaysBuild, Default, DefaultEnvironment  # pylint: disable=import-error

env = DefaultEnvironment()
env.Replace(SIZEPRINTCMD="size $SOURCES", PROGSUFFIX="")

target_bin = env.BuildProgram()
exec_action = env.VerboseAction("$SOURCE $PROGRAM_ARGS", "Executing $SOURCE")
AlwaysBuild(env.Alias("exec", target_bin, exec_action))
AlwaysBuild(env.Alias("upload", target_bin, exec_action))
AlwaysBuild(env.Alias("size", target_bin, env.VerboseAction("$SIZEPRINTCMD", "Calculating size $SOURCE")))
Default([target_bin])
