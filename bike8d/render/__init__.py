"""Offscreen rendering (the only package that touches OpenGL): scene -> RGBA image, depth, visibility.

moderngl on an EGL context (Mesa's llvmpipe software rasteriser when no GPU is present); no display.
"""
