"""Groceries (cans, bottles, cartons, packages, the cookie box) and the basket."""

from vlcp_gym.objects.shapes import bottle, can, carton, make_model, open_box, package

RED = (0.78, 0.1, 0.1, 1)
WHITE = (0.93, 0.93, 0.9, 1)

MODELS = [
    make_model("alphabet_soup", 0.35, can(0.033, 0.10, RED, WHITE)),
    make_model("tomato_sauce", 0.30, can(0.034, 0.085, (0.55, 0.05, 0.05, 1), (0.2, 0.55, 0.15, 1))),
    make_model(
        "salad_dressing", 0.30, bottle(0.03, 0.16, (0.9, 0.78, 0.45, 1), (0.15, 0.45, 0.2, 1), (0.1, 0.3, 0.1, 1))
    ),
    make_model("cream_cheese", 0.23, package((0.09, 0.055, 0.035), (0.82, 0.86, 0.92, 1), (0.1, 0.25, 0.65, 1))),
    make_model("butter", 0.25, package((0.10, 0.05, 0.035), (0.98, 0.88, 0.35, 1), (0.85, 0.2, 0.15, 1))),
    make_model("milk", 0.40, carton((0.065, 0.065, 0.17), WHITE, (0.2, 0.45, 0.85, 1), (0.2, 0.45, 0.85, 1))),
    make_model("ketchup", 0.35, bottle(0.028, 0.18, (0.85, 0.08, 0.04, 1), WHITE, WHITE, neck_frac=0.22)),
    make_model(
        "bbq_sauce", 0.35, bottle(0.03, 0.16, (0.32, 0.14, 0.06, 1), (0.98, 0.55, 0.1, 1), (0.05, 0.05, 0.05, 1))
    ),
    make_model("new_salad_dressing", 0.30, bottle(0.03, 0.17, (0.62, 0.82, 0.45, 1), WHITE, (0.8, 0.1, 0.1, 1))),
    make_model(
        "orange_juice",
        0.40,
        carton((0.065, 0.065, 0.17), (0.98, 0.55, 0.08, 1), (0.98, 0.55, 0.08, 1), (0.2, 0.6, 0.2, 1)),
    ),
    make_model("chocolate_pudding", 0.12, package((0.085, 0.06, 0.04), (0.4, 0.22, 0.11, 1), (0.95, 0.9, 0.75, 1))),
    # A box of cookies lying flat: 16 x 11 cm, 5 cm tall, red with a cream panel on top.
    make_model("cookies", 0.25, package((0.16, 0.11, 0.05), (0.72, 0.12, 0.1, 1), (0.95, 0.88, 0.7, 1))),
    make_model("basket", 0.6, open_box((0.22, 0.17, 0.07), 0.008, 0.012, (0.62, 0.45, 0.25, 1), (0.45, 0.3, 0.15, 1))),
]
