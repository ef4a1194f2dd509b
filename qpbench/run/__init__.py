"""Cases and flying them: in this process, in isolated workers, or as sweeps on a pool."""
