"""Copy dqn.onnx with a float32 input, for TensorRT 8.2 (JetPack 4.6), which takes no uint8 input.

`deepflight export` writes dqn.onnx taking uint8 frames (N, 4, 84, 84) and casting them to
float inside the graph; the network's own scaling follows the cast. Declaring the input
float32 makes that cast float -> float, a no-op, so the engine takes the same 0..255 pixel
values as floats (the runner's trt backend feeds them so). Prints the input's name.

    python3 onnx_float_input.py dqn.onnx dqn_float_input.onnx

Python 3.6 compatible; needs the onnx package (pip install onnx, on the device or not).
"""
import sys


def main(argv):
    if len(argv) != 3:
        sys.stderr.write(__doc__)
        return 2
    import onnx

    model = onnx.load(argv[1])
    inputs = [i for i in model.graph.input if i.name not in {t.name for t in model.graph.initializer}]
    if len(inputs) != 1:
        sys.stderr.write("%s: expected one input, found %d\n" % (argv[1], len(inputs)))
        return 1
    t = inputs[0].type.tensor_type
    if t.elem_type not in (onnx.TensorProto.UINT8, onnx.TensorProto.FLOAT):
        sys.stderr.write("%s: input %s is %s, expected uint8\n"
                         % (argv[1], inputs[0].name, onnx.TensorProto.DataType.Name(t.elem_type)))
        return 1
    t.elem_type = onnx.TensorProto.FLOAT
    onnx.checker.check_model(model)
    onnx.save(model, argv[2])
    print(inputs[0].name)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
