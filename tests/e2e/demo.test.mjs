// Demo mode with a picked cell: the page lists the shipped cells (cells/), rebuilds its
// in-page twin from the one picked, calibrates it within 0.05 mm of the twin's ground truth
// with the picker locked while it runs, and an impossible-by-design cell fails with the
// reason that tells the operator what to change.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import path from 'node:path';
import {
  startBridge, launchBrowser, watchErrors, OUT_DIR, waitForResult, TOOL_DATA_LINE,
} from './lib.mjs';

const RUN_TIMEOUT_MS = 5 * 60 * 1000;

/** Opens the demo page (the bridge only serves the files) and waits for the picker. */
async function openDemo(browser, url) {
  const page = await browser.newPage({ viewport: { width: 1400, height: 1100 } });
  const errors = watchErrors(page);
  await page.goto(`${url}?demo`);
  await page.locator('#cell-picker').waitFor({ state: 'visible', timeout: 20000 });
  return { page, errors };
}

test('demo mode calibrates a picked cell within 0.05 mm of its ground truth', { timeout: RUN_TIMEOUT_MS + 60000 }, async () => {
  const bridge = await startBridge();
  const browser = await launchBrowser();
  try {
    const { page, errors } = await openDemo(browser, bridge.url);
    const values = await page.locator('#cell-select option').evaluateAll((os) => os.map((o) => o.value));
    assert.ok(values.length >= 17, `the picker lists the shipped cells: ${values}`);
    assert.equal(values[0], 'reference.json');
    assert.ok(values.includes('impossible/two_tools.json'), `${values}`);

    await page.selectOption('#cell-select', 'cone45_vga.json');
    await page.locator('#cell-info', { hasText: '640 x 480 px camera' }).waitFor({ timeout: 10000 });
    await page.locator('#log', { hasText: 'demo cell cone45_vga.json' }).waitFor({ timeout: 10000 });
    await page.fill('#speed', '100');
    await page.click('#btn-start');
    await page.waitForFunction(() => /move [1-9]/.test(document.getElementById('run-status').textContent), null, { timeout: 60000 });
    assert.ok(await page.locator('#cell-select').isDisabled(), 'the cell cannot change while a calibration runs');
    await page.screenshot({ path: path.join(OUT_DIR, 'demo-cell-running.png') });

    const end = await waitForResult(page, { timeoutMs: RUN_TIMEOUT_MS });
    assert.match(end.toolData, TOOL_DATA_LINE, `no result: ${end.error}`);
    const truth = await page.locator('#r-truth').textContent();
    const m = /error ([\d.]+) mm; tool axis ([\d.]+) deg off/.exec(truth);
    assert.ok(m, `no ground-truth line: ${truth}`);
    assert.ok(Number(m[1]) <= 0.05, `TCP error ${m[1]} mm > 0.05 mm`);
    assert.ok(!(await page.locator('#cell-select').isDisabled()), 'the picker is free again once finished');
    await page.screenshot({ path: path.join(OUT_DIR, 'demo-cell.png'), fullPage: true });
    assert.deepEqual(errors, []);
  } finally {
    await browser.close();
    await bridge.stop();
  }
});

test('an impossible demo cell fails with what the operator must change', { timeout: 120000 }, async () => {
  const bridge = await startBridge();
  const browser = await launchBrowser();
  try {
    const { page, errors } = await openDemo(browser, bridge.url);
    for (const [cell, advice] of [
      ['impossible/two_tools.json', /remove the other object/],
      ['impossible/tool_never_in_view.json', /tool is in view/],
    ]) {
      await page.selectOption('#cell-select', cell);
      await page.locator('#cell-info', { hasText: 'Impossible by design' }).waitFor({ timeout: 10000 });
      await page.click('#btn-start');
      const end = await waitForResult(page, { timeoutMs: RUN_TIMEOUT_MS });
      assert.match(end.error, advice, `${cell}: ${end.error}`);
      assert.doesNotMatch(end.toolData, /TOOL_DATA/, `${cell} must not give a result`);
      if (cell.includes('two_tools')) {
        await page.screenshot({ path: path.join(OUT_DIR, 'demo-impossible.png') });
      }
    }
    assert.deepEqual(errors, []);
  } finally {
    await browser.close();
    await bridge.stop();
  }
});
