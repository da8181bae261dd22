"""A stand-in for the ``openni`` package (OpenNI2's Python bindings): ``openni.openni2`` and
``openni.utils``, installed into ``sys.modules`` by the tests' fixture."""
