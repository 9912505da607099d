"""The bounds this server keeps on the work a request may cause, each number in one place (docs/server.md, "Bounds",
says how each was chosen). The solver's own bounds (triangles in a check, scene file size, YAML values, particles)
live beside the code that applies them and are listed there too."""

# requests whose body is validated (scenes, meshes, sweeps) at once in worker threads; the rest wait their turn
CHECK_THREADS = 4

# a request body (a job, a sweep, an uploaded or inline mesh): 1 MiB holds an inline mesh of ~20 000 faces (--max-body-bytes)
DEFAULT_MAX_BODY_BYTES = 1 << 20
