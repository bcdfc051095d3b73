"""(being written)"""

def configure(parser):
    pass


def main(args):
    return 1
