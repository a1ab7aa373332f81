"""The real-OpenGL consumer exists here: Mesa's llvmpipe through EGL, GL 3.3 core or newer."""
import pytest


@pytest.mark.gl
def test_gl_context_is_real(gl_context):
    assert gl_context.version_code >= 330
    fbo = gl_context.simple_framebuffer((4, 4))
    fbo.use()
    fbo.clear(0.25, 0.5, 1.0, 1.0)
    data = fbo.read(components=4)
    assert data[:4] == bytes([64, 128, 255, 255])
