name: ../../escape
