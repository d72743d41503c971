"""Hypothesis strategies for broadcast-like cameras (the real pose ranges of shared/README)."""

from hypothesis import strategies as st

from kalicalib.camera import Camera

SIZE = (960, 540)


@st.composite
def broadcast_cameras(draw, centred=True, distortion=False):
    centre = [draw(st.floats(1300, 1500)), draw(st.floats(2400, 4200)), draw(st.floats(-1600, -600))]
    target = [draw(st.floats(200, 2600)), draw(st.floats(300, 1200)), 0.0]
    focal = draw(st.floats(800, 4000))
    roll = draw(st.floats(-7, 7))
    pp = None if centred else (draw(st.floats(-900, 1300)), draw(st.floats(-250, 630)))
    cam = Camera.look_at(centre, target, focal, SIZE, roll_deg=roll, principal_point=pp)
    if distortion:
        k1 = draw(st.floats(-0.12, -0.0))
        cam = Camera(K=cam.K, R=cam.R, T=cam.T, kc=[k1, 0, 0, 0, 0], image_size=SIZE)
    return cam
