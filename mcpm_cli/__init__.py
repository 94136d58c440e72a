"""The ``mcpm`` command line: joins :mod:`dynamics` and :mod:`allocator`."""
