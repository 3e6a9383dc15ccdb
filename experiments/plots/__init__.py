"""Every figure, drawn with one style and one colour per estimator."""
