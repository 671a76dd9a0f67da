"""Headless rendering (moderngl on EGL, one dedicated GL thread): normals, depth, part,
triangle id, mask and geometric edges of a mesh in a pose."""

from .renderer import Renderer, RenderOutput, get_renderer

__all__ = ["Renderer", "RenderOutput", "get_renderer"]
