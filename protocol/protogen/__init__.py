"""The protocol generator, split like pymavlink's: ``parse`` reads and validates htetro.json,
``emit_cpp``, ``emit_py`` and ``emit_md`` turn the validated definition into the firmware header, the
Python codec and the reference part of protocol/README.md. The hand-written runtimes the outputs use
live in real files (firmware/core/protocol_runtime.h, host/htetro/_protocol_runtime.py)."""
