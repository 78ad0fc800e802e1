"""The training wing, which the extension does not ship: training (`train`), evaluation (`evaluate`, `lpips`),
the FaceScape-format reader (`facescape`), fitting the change model (`fit_change`) and the teacher
(`calibrate_teacher`). It needs torch, SciPy, OpenCV and tqdm (`pip install .[training]`); the runtime
beside it never imports it."""

from ..optional import require

require("the training wing (semm_model.training)",
        {"torch": "torch==2.13.0", "scipy": "scipy", "cv2": "opencv-python-headless<4.12", "tqdm": "tqdm"})
