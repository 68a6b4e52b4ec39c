"""Training the learned segmentation (the ``train`` extra: PyTorch, onnx).

``data`` reads a rendered dataset (numpy only); ``net`` (the U-Net) and ``train`` import
PyTorch and are never imported at run time: the runtime is
``qpservo.perception.unet.UNetSegmenter`` through ``cv2.dnn``.
"""
