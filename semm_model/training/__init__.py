"""The training wing, which the extension does not ship: training (`train`), evaluation (`evaluate`, `lpips`),
the FaceScape-format reader (`facescape`), fitting the change model (`fit_change`) and the teacher
(`calibrate_teacher`). It needs torch, SciPy, OpenCV and tqdm (`pip install .[training]`); the runtime
beside it never imports it."""
