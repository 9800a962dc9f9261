"""G-buffers from elsewhere and back: file formats (`formats`, `exr`), the conventions a
file is stored in (`conventions`), decoding into clao's own G-buffer (`decode`), frame
sequences and their cameras (`sequence`) and the multi-layer EXR export (`export`).

Everything here is host-side numpy; nothing touches a device. Errors are `UserError`s
naming the file, the channel or frame, and the fix.
"""
