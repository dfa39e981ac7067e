"""Pictures of a run: :mod:`.preview` (a PNG drawn on the CPU, no extra install), :mod:`.blender` (a .blend,
renders and videos made by Blender in a child process, the optional ``blender`` extra), :mod:`.png`."""
