"""The bounds this server keeps on the work a request may cause, each number in one place (docs/server.md, "Bounds",
says how each was chosen). The solver's own bounds (triangles in a check, scene file size, YAML values, particles)
live beside the code that applies them and are listed there too."""

# requests whose body is validated (scenes, meshes, sweeps) at once in worker threads; the rest wait their turn
CHECK_THREADS = 4

# a request body (a job, a sweep, an uploaded or inline mesh): 1 MiB holds an inline mesh of ~20 000 faces (--max-body-bytes)
DEFAULT_MAX_BODY_BYTES = 1 << 20

# a request's headers must be in this long after its connection opens (or its first byte after a response), and its
# body this long after its headers (1 MiB at 20 kB/s); uvicorn's own keep-alive timeout (5 s) closes an idle connection
HEADER_TIMEOUT_S = 10.0
BODY_TIMEOUT_S = 60.0
# open connections; more are closed as soon as they are accepted. Below the usual open-files limit (1 024) with room for
# the store's connections, result files and the viewer; lowered at start where the process's limit is lower
MAX_CONNECTIONS = 512
FILES_KEPT_FREE = 256  # descriptors left to the rest of the server under the open-files limit

# the log: a message repeated more than this many times in a window is counted instead of written
LOG_REPEATS, LOG_WINDOW_S = 5, 60.0
