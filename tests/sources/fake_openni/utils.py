class OpenNIError(Exception):
    def __init__(self, code, message, logfile=None):
        Exception.__init__(self, code, message, logfile)
        self.code, self.message = code, message


class InitializationError(Exception):
    pass
